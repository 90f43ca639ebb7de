# PX4 in OFFBOARD: setpoints are pre-streamed for more than 1 s before the switch and must
# stay above 2 Hz; after COM_OF_LOSS_T (default 1 s) without them PX4 runs COM_OBL_RC_ACT.
flight_controller:
  kind: mavlink
  connection: udpin:0.0.0.0:14540   # PX4 SITL instance 0 offboard port
  profile: px4
  system_id: 1
  setpoint_rate_hz: 20
  pre_stream_s: 1.5
  max_speed_mps: 0.5
  arm: true
  signing:
    passphrase: swarm-field-test    # SHA-256, as MAVProxy's "signing setup"
