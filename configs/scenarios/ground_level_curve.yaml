# Realistic level curve tracking, after the paper's Robotarium experiment (Fig. Robo4): 4
# unicycle robots on a line graph follow the level curve z = 2 of the virtual non-convex field,
# at the robots' 0.2 m/s. k2/k1 is kept small so the sweep along the curve stays under the
# speed limit and tracking stays accurate (the paper: small k2/k1 is slow but accurate).
name: ground_level_curve
description: 4 unicycle robots, line graph, level curve z = 2 of the non-convex field
seed: 13
field: {kind: nonconvex}
swarm:
  positions_m: [[0.9, -0.3], [1.1, -0.2], [1.3, -0.1], [1.5, 0.0]]
  initial_heading: [-1.0, 0.0]
graph: {kind: line}
vehicle: {kind: unicycle, projection_distance_m: 0.05, max_speed_mps: 0.2, max_turn_rate_rps: 3.6}
controller:
  mission: {kind: level_curve, z_desired: 2.0, k1: 0.5, k2: 0.08}
  measurement: {kind: field}
  speed_limit: {max_speed_mps: 0.2, profile: tanh}
  formation: {gain: 0.5, spacing_m: 0.25, axes: [q]}
sensing: {position_noise_m: 0.01}
arena: {polygon: [[-1.6, -1.2], [1.6, -1.2], [1.6, 1.2], [-1.6, 1.2]], margin_m: 0.5}  # a 3.2 m x 2.4 m arena
safety: {min_separation_m: 0.12, separation_buffer_m: 0.05, fence_margin_m: 0.1}  # 0.11 m robots, as ground_arena
run: {dt_s: 0.05, duration_s: 60.0}
criteria: {kind: level_curve, max_level_curve_mae: 0.1, max_separation_violations: 0, max_fence_violations: 0}
process: {control_rate_hz: 20.0, autopilot_profile: ardupilot_rover}
