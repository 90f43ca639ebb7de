# A mixed swarm: 2 miniature blimps (0.7 m envelopes, flying 0.8-2.5 m up) and 2 ground robots
# (under 0.5 m tall) in one 4 m x 4 m room seek a lamp through z = 1/I, on one complete graph:
# each robot learns the body frame from every other's position, whatever it is. Light sensors
# are noisy (5 %) and drop a fifth of their samples; motion capture gives 2 cm noise. The
# blimps' velocity loop has a 1.5 s time constant; the ground robots turn on the spot. One
# speed limit for all (0.2 m/s, the ground robots' top speed): the strategy turns the swarm by
# speed differences, which a robot at its own top speed cannot make. No formation term: on a
# complete graph λq stays at its start value (the paper's lemma), while blimp_room's
# formation along q and n, with the blimps lagging the ground robots, pulled this swarm into
# a near-square (λn/λq 0.99) where one robot's body frame turned the other way round and the
# swarm circled in process mode (2 of 2 runs); without it λn/λq stays below 0.9.
# Separation counts between robots in overlapping altitude bands only: the blimps keep 0.4 m
# (+0.1 m) from each other and the ground robots from each other, but a blimp may pass over a
# ground robot (docs/safety.md, "Altitude bands").
name: mixed_room
description: 2 blimps over 2 ground robots, 4 m x 4 m room, lamp through 1/I, altitude bands
seed: 21
field: {kind: light, source_m: [1.0, 0.9], power: 200.0, height_m: 1.0, ambient: 20.0}
swarm:
  positions_m: [[-1.5, -0.7], [-1.3, -1.2], [-1.0, -1.6], [-0.8, -0.9]]
  initial_heading: [1.0, 0.0]
graph: {kind: complete}
vehicle: {kind: blimp, time_constant_s: 1.5, max_speed_mps: 0.3, max_accel_mps2: 0.2}
robots:  # r1 and r3 are blimps (the scenario's vehicle), r2 and r4 ground robots
  - {autopilot_profile: ardupilot_copter, altitude_band_m: [0.8, 2.5]}
  - {vehicle: {kind: unicycle, projection_distance_m: 0.05, max_speed_mps: 0.2, max_turn_rate_rps: 3.6}, autopilot_profile: ardupilot_rover, altitude_band_m: [0.0, 0.5]}
  - {autopilot_profile: ardupilot_copter, altitude_band_m: [0.8, 2.5]}
  - {vehicle: {kind: unicycle, projection_distance_m: 0.05, max_speed_mps: 0.2, max_turn_rate_rps: 3.6}, autopilot_profile: ardupilot_rover, altitude_band_m: [0.0, 0.5]}
controller:
  mission: {kind: source_seeking, k1: 12.0, stop_below_z: 0.0056}
  perception: {epsilon: 0.01}
  measurement: {kind: inverse_intensity, saturation: 60000.0}
  filter: {kind: kalman, process_accel_std: 0.002, relative_noise: 0.05, noise_floor: 0.0001, max_prediction_s: 1.0}
  speed_limit: {max_speed_mps: 0.2, profile: tanh}
  # keeps a blimp from orbiting the lamp on its own and pulling the swarm's centre away after the
  # goal (5 % of seeds without it): docs/safety.md, "Formation spacing"
  formation: {gain: 0.3, spacing_m: 0.7, axes: [q, n]}
sensing: {light_noise_relative: 0.05, dropout_probability: 0.2, position_noise_m: 0.02}
arena: {polygon: [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]], margin_m: 1.0}  # the 4 m x 4 m room, walls at +-2 m
safety: {min_separation_m: 0.4, separation_buffer_m: 0.1, fence_margin_m: 0.3}  # blimp envelopes 0.35 m wide, ground robots up to 0.35 m: touching below 0.4 m within a band
run: {dt_s: 0.05, duration_s: 90.0}
criteria: {kind: source_seeking, goal_radius_m: 0.4, max_time_to_goal_s: 60.0, max_final_distance_m: 0.8, max_separation_violations: 0, max_fence_violations: 0}
process: {control_rate_hz: 20.0, autopilot_profile: ardupilot_copter}
