# Realistic, and hard on the safety filter: 6 small differential-drive robots of ground_arena
# set down in a heap near the arena's south-west (seeded random starts in a 1 m disc, 0.13 m
# apart at least). Without the safety filter robots collide (closer than 0.12 m, centre to
# centre) and leave the arena in many seeds; with it, none should. From a random heap the
# strategy itself often fails (no distinct principal axis: see ground_arena's note).
# benchmarks/safety_sweep.py runs 500 seeds of it with the filter on and off.
name: dense_arena
description: 6 unicycle robots, dense random start by an edge, 3 m x 2 m arena, convex field
seed: 22
field: {kind: convex, source_m: [0.9, 0.4]}
swarm:
  random: {count: 6, center_m: [-0.9, -0.3], radius_m: 0.5, min_separation_m: 0.13}
  initial_heading: [1.0, 0.4]
graph: {kind: complete}
vehicle: {kind: unicycle, projection_distance_m: 0.05, max_speed_mps: 0.2, max_turn_rate_rps: 3.6}
controller:
  mission: {kind: source_seeking, k1: 0.2}
  measurement: {kind: field}
  speed_limit: {max_speed_mps: 0.2, profile: tanh}
  formation: {gain: 0.5, spacing_m: 0.3, axes: [q]}
sensing: {position_noise_m: 0.01}
arena: {polygon: [[-1.5, -1.0], [1.5, -1.0], [1.5, 1.0], [-1.5, 1.0]], margin_m: 0.5}  # the 3 m x 2 m arena
safety: {min_separation_m: 0.12, separation_buffer_m: 0.05, fence_margin_m: 0.1}  # as ground_arena
run: {dt_s: 0.033, duration_s: 60.0}
criteria: {kind: source_seeking, goal_radius_m: 0.25, max_time_to_goal_s: 50.0, max_final_distance_m: 0.4, max_separation_violations: 0, max_fence_violations: 0}
process: {control_rate_hz: 20.0, autopilot_profile: ardupilot_rover}
