# A ground robot on ArduPilot Rover, GUIDED velocity over a UDP link from mavlink-router.
flight_controller:
  kind: mavlink
  connection: udpin:0.0.0.0:14551
  profile: ardupilot_rover
  system_id: 1                      # a companion computer may share the vehicle's id
  setpoint_rate_hz: 10              # GUID_TIMEOUT-style stop after 3 s without setpoints
  max_speed_mps: 0.2
  arm: true
  pose:
    source: global_position_int     # outdoors: GPS about one origin shared by the swarm
    origin: {latitude_deg: 52.0116, longitude_deg: 4.3571}
