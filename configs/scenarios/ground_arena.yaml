# Realistic: 4 differential-drive robots (Robotarium-like, 0.2 m/s, turn rate 3.6 rad/s) in a
# 3 m x 2 m arena with a virtual convex field projected on the floor, complete graph with the
# q-formation term (the paper's 4-robot experiment). Positions from overhead tracking (1 cm).
# k1 is chosen so that speeds stay below the 0.2 m/s limit over most of the arena: where every
# robot is saturated their speeds are equal and the shape cannot turn (with profile: clamp, from
# a cluster start, this swarm drives straight out of the arena; tests/sim_hil/test_saturation.py).
# The robots start in a loose line across the heading, as one would set them down: the body
# frame needs a distinct principal axis (λq > λn). From a near-isotropic start (a 0.4 m x
# 0.5 m cluster, this scenario's first version) each robot's q̂ is decided by its own noise
# and latency: in process mode 3 of 14 runs had one robot's q̂ the other way round and the
# swarm spun on the spot, while lockstep (no latency) always succeeded.
name: ground_arena
description: 4 unicycle robots, 0.2 m/s, 3 m x 2 m arena, virtual convex field
seed: 12
field: {kind: convex, source_m: [0.9, 0.4]}
swarm:
  positions_m: [[-1.2, -0.2], [-1.05, -0.45], [-1.2, -0.7], [-1.05, -0.95]]
  initial_heading: [1.0, 0.2]
graph: {kind: complete}
vehicle: {kind: unicycle, projection_distance_m: 0.05, max_speed_mps: 0.2, max_turn_rate_rps: 3.6}
controller:
  mission: {kind: source_seeking, k1: 0.2}
  measurement: {kind: field}
  speed_limit: {max_speed_mps: 0.2, profile: tanh}
  formation: {gain: 0.5, spacing_m: 0.3, axes: [q]}
sensing: {position_noise_m: 0.01}
arena: {polygon: [[-1.5, -1.0], [1.5, -1.0], [1.5, 1.0], [-1.5, 1.0]], margin_m: 0.5}  # the 3 m x 2 m arena
safety: {min_separation_m: 0.12, separation_buffer_m: 0.05, fence_margin_m: 0.1}  # 0.11 m robots: the filter keeps 0.17 m centre to centre and 0.1 m off the arena's edge
run: {dt_s: 0.033, duration_s: 60.0}
criteria: {kind: source_seeking, goal_radius_m: 0.2, max_time_to_goal_s: 45.0, max_final_distance_m: 0.4, max_separation_violations: 0, max_fence_violations: 0}
process: {control_rate_hz: 20.0, autopilot_profile: ardupilot_rover}
