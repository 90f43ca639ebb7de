# A miniature blimp: Raspberry Pi companion computer, ArduPilot Blimp on the serial port, a
# BH1750 light sensor on I2C bus 1, positions from motion capture fed to the autopilot's EKF
# (LOCAL_POSITION_NED in the room's shared frame), Zenoh through the lab's router.
robot_id: blimp1
vehicle_kind: blimp
initial_heading: [1.0, 0.0]
autopilot:
  kind: mavlink
  connection: /dev/ttyAMA0
  baud_rate: 921600
  profile: ardupilot_blimp
  system_id: 255            # ArduPilot accepts RC override only from MAV_GCS_SYSID (SYSID_MYGCS)
  max_speed_mps: 0.3
  setpoint_rate_hz: 10.0
  arm: false                # the pilot arms; the agent takes over once armed (start.trigger)
  pose: {source: local_position_ned, max_age_s: 0.5}
light_sensor:
  kind: bh1750
  bus: 1
  address: 0x23
relative_positions:
  kind: zenoh_poses
  max_pose_age_s: 0.5
  neighbours: {kind: all}
  plausibility: {max_speed_mps: 1.0}   # the fastest robot of the swarm, with room to spare
arena: {polygon: [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]], margin_m: 1.0}   # the room; poses outside refused
safety: {min_separation_m: 0.4, separation_buffer_m: 0.1, fence_margin_m: 0.3,
         response_time_s: 1.5}   # docs/safety.md; the velocity loop's time constant
controller:
  mission: {kind: source_seeking, k1: 12.0, stop_below_z: 0.0056}
  measurement: {kind: inverse_intensity, saturation: 54000.0}
  filter: {kind: kalman, process_accel_std: 0.002, relative_noise: 0.05, noise_floor: 0.0001}
  speed_limit: {max_speed_mps: 0.3, profile: tanh}
  formation: {gain: 0.3, spacing_m: 0.7, axes: [q, n]}  # above the filter's 0.5 m: docs/safety.md
rates: {control_hz: 20.0, pose_hz: 20.0, telemetry_hz: 10.0}
zenoh:
  swarm_id: lab
  session: {kind: client, connect: ["tls/192.168.1.10:7447"]}
  # Mutual TLS with the swarm CA's certificates and per-robot access control (issued by
  # `swarm deploy render`; drivers/zenoh_link/security.py).
  security:
    kind: mtls
    ca_certificate: /etc/swarm/pki/ca.pem
    certificate: /etc/swarm/pki/robot.blimp1.g1.pem
    private_key: /etc/swarm/pki/robot.blimp1.g1.key
    revoked: /etc/swarm/pki/revoked.json
    roster:
      robots: {blimp1: robot.blimp1.g1, blimp2: robot.blimp2.g1, blimp3: robot.blimp3.g1}
      observers: [gcs.gcs.g1]
blackbox: {directory: /var/log/swarm/blackbox, max_file_mb: 256}
start: {trigger: armed}
