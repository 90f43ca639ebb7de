# Realistic: 4 miniature blimps (0.7 m envelopes) in a 4 m x 4 m room seek a real lamp through
# z = 1/I. Light sensors are noisy (5 %) and drop a fifth of their samples, as in the paper's
# blimp experiments ("many missing measurements"); motion capture gives 2 cm position noise.
# The blimps' velocity loop has a 1.5 s time constant and a 0.3 m/s top speed. Each blimp stops
# once its filtered z is below 0.0056 (I > 180 lux, within about 0.5 m of the lamp): the paper's
# termination condition z_i < z-bar, since 1/I has no zero at the lamp to slow the swarm down.
name: blimp_room
description: 4 blimps, 0.3 m/s, 4 m x 4 m room, lamp through 1/I, noisy light, dropouts
seed: 11
field: {kind: light, source_m: [1.0, 0.9], power: 200.0, height_m: 1.0, ambient: 20.0}
swarm:
  positions_m: [[-1.5, -0.7], [-1.3, -1.2], [-1.0, -1.6], [-0.8, -0.9]]
  initial_heading: [1.0, 0.0]
graph: {kind: complete}
vehicle: {kind: blimp, time_constant_s: 1.5, max_speed_mps: 0.3, max_accel_mps2: 0.2}
controller:
  mission: {kind: source_seeking, k1: 12.0, stop_below_z: 0.0056}
  perception: {epsilon: 0.01}
  measurement: {kind: inverse_intensity, saturation: 60000.0}
  filter: {kind: kalman, process_accel_std: 0.002, relative_noise: 0.05, noise_floor: 0.0001, max_prediction_s: 1.0}
  speed_limit: {max_speed_mps: 0.3, profile: tanh}
  # 0.7 m: 0.2 m above the filter's 0.5 m, so the formation itself keeps the blimps apart and the
  # filter only trims; at 0.6 m the two fight and 16 % of seeds swirl without reaching the lamp
  # (docs/safety.md, "Formation spacing").
  formation: {gain: 0.3, spacing_m: 0.7, axes: [q, n]}
sensing: {light_noise_relative: 0.05, dropout_probability: 0.2, position_noise_m: 0.02}
arena: {polygon: [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]], margin_m: 1.0}  # the 4 m x 4 m room, walls at +-2 m
safety: {min_separation_m: 0.4, separation_buffer_m: 0.1, fence_margin_m: 0.3}  # envelopes 0.35 m wide: touching below 0.4 m; the filter keeps 0.5 m and 0.3 m off the walls
run: {dt_s: 0.05, duration_s: 90.0}
criteria: {kind: source_seeking, goal_radius_m: 0.4, max_time_to_goal_s: 60.0, max_final_distance_m: 0.8, max_separation_violations: 0, max_fence_violations: 0}
process: {control_rate_hz: 20.0, autopilot_profile: ardupilot_copter}
