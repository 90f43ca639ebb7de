# An indoor blimp on ArduPilot Blimp firmware, flown in VELOCITY mode through RC override.
# The companion computer talks to the flight controller's TELEM2 port.
flight_controller:
  kind: mavlink
  connection: /dev/ttyAMA0,921600
  profile: ardupilot_blimp
  # ArduPilot accepts RC_CHANNELS_OVERRIDE only from its GCS system id (MAV_GCS_SYSID,
  # SYSID_MYGCS before 4.7; default 255): ours must be that id.
  system_id: 255
  component_id: 191
  max_speed_mps: 0.3
  arm: false
  blimp:
    gcs_system_id: 255
    override_rate_hz: 10
    read_vehicle_parameters: true   # LOIT_MAX_VELX/Y, SIMPLE, RCMAP_*, RCn_* from the blimp
  pose:
    source: local_position_ned      # motion capture fed to the EKF, common origin
  signing:
    key_file: /etc/swarm/mavlink_signing.key
