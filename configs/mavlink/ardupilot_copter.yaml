# A blimp (or multirotor) running ArduCopter firmware: GUIDED velocity, altitude held by Copter.
flight_controller:
  kind: mavlink
  connection: tcp:127.0.0.1:5760    # ArduPilot SITL instance 0
  profile: ardupilot_copter
  setpoint_rate_hz: 10
  max_speed_mps: 0.5
  hold_mode: LOITER                 # instead of BRAKE when control is released
