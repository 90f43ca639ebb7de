# Paper Fig. Sim1 (left): source seeking, 4 agents, complete graph, convex field z = |r|^2.
name: sim1_left
description: 4 agents, complete graph, convex field
paper_figure: Sim1 (left)
seed: 1
field: {kind: convex}
swarm:
  positions_m: [[1.2, 2.2], [1.6, 2.0], [2.0, 1.8], [2.4, 1.6]]
  initial_heading: [-1.0, -1.0]
graph: {kind: complete}
vehicle: {kind: integrator}
controller:
  mission: {kind: source_seeking, k1: 1.0}
  perception: {epsilon: 0.01}
run: {dt_s: 0.01, duration_s: 10.0}
criteria: {kind: source_seeking, goal_radius_m: 0.25, max_time_to_goal_s: 5.0, max_final_distance_m: 1.5}
