# A differential-drive ground robot: ArduPilot Rover over USB, a TSL2591 light sensor, peers
# found on the robot network without a router (Zenoh peer mode with gossip).
robot_id: rover1
vehicle_kind: ground_robot
initial_heading: [0.0, 1.0]
autopilot:
  kind: mavlink
  connection: /dev/ttyACM0
  baud_rate: 115200
  profile: ardupilot_rover
  max_speed_mps: 0.2
  setpoint_rate_hz: 10.0
  arm: false
  pose: {source: local_position_ned}
light_sensor:
  kind: tsl2591
  bus: 1
relative_positions:
  kind: zenoh_poses
  max_pose_age_s: 0.5
  neighbours: {kind: k_nearest, k: 3}
arena: {polygon: [[-1.5, -1.0], [1.5, -1.0], [1.5, 1.0], [-1.5, 1.0]], margin_m: 0.5}  # 3 m x 2 m
safety: {min_separation_m: 0.12, separation_buffer_m: 0.05, fence_margin_m: 0.1}   # docs/safety.md
controller:
  mission: {kind: source_seeking, k1: 0.2}
  measurement: {kind: inverse_intensity}
  filter: {kind: kalman}
  speed_limit: {max_speed_mps: 0.2, profile: tanh}
  formation: {gain: 0.5, spacing_m: 0.3, axes: [q]}
zenoh:
  swarm_id: arena
  session: {kind: peer, listen: ["tcp/0.0.0.0:7447"], connect: ["tcp/10.0.0.11:7447"], gossip: true}
  # An open network, said out loud: any machine on the arena's network can steer this robot.
  # The agent warns at every start. Use {kind: mtls, ...} (configs/agents/blimp.yaml) to fly.
  security: {kind: none}
blackbox: {directory: logs/blackbox}
start: {trigger: mode, mode: GUIDED}
