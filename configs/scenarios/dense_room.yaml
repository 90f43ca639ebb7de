# Realistic, and hard on the safety filter: 4 miniature blimps of blimp_room set down close
# together near a corner of the 4 m x 4 m room (seeded random starts in a 1 m disc, so every
# blimp is within 1 m of every other; 0.5 m apart at least, the separation the filter keeps).
# Without the safety filter blimps touch (closer than 0.4 m) in every seed tried; with it,
# none should, and none may leave the room. benchmarks/safety_sweep.py runs 500 seeds of it with the filter on and off.
name: dense_room
description: 5 blimps, dense random start near a corner, 4 m x 4 m room, lamp through 1/I
seed: 21
field: {kind: light, source_m: [1.0, 0.9], power: 200.0, height_m: 1.0, ambient: 20.0}
swarm:
  random: {count: 4, center_m: [-1.1, -1.1], radius_m: 0.5, min_separation_m: 0.5}
  initial_heading: [1.0, 0.0]
graph: {kind: complete}
vehicle: {kind: blimp, time_constant_s: 1.5, max_speed_mps: 0.3, max_accel_mps2: 0.2}
controller:
  mission: {kind: source_seeking, k1: 12.0, stop_below_z: 0.0056}
  perception: {epsilon: 0.01}
  measurement: {kind: inverse_intensity, saturation: 60000.0}
  filter: {kind: kalman, process_accel_std: 0.002, relative_noise: 0.05, noise_floor: 0.0001, max_prediction_s: 1.0}
  speed_limit: {max_speed_mps: 0.3, profile: tanh}
  formation: {gain: 0.3, spacing_m: 0.6, axes: [q, n]}
sensing: {light_noise_relative: 0.05, dropout_probability: 0.2, position_noise_m: 0.02}
arena: {polygon: [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]], margin_m: 1.0}  # the room, walls at +-2 m
safety: {min_separation_m: 0.4, separation_buffer_m: 0.1, fence_margin_m: 0.3}  # as blimp_room
run: {dt_s: 0.05, duration_s: 90.0}
criteria: {kind: source_seeking, goal_radius_m: 0.5, max_time_to_goal_s: 75.0, max_final_distance_m: 0.9, max_separation_violations: 0, max_fence_violations: 0}
process: {control_rate_hz: 20.0, autopilot_profile: ardupilot_copter}
