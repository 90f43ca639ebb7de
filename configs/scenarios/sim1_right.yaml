# Paper Fig. Sim1 (right): 7 agents, complete graph, convex field, starting *up* the gradient
# (n initially points away from the source); the shape still turns to the source.
name: sim1_right
description: 7 agents, complete graph, convex field, heading up the gradient at t = 0
paper_figure: Sim1 (right)
seed: 1
field: {kind: convex}
swarm:
  positions_m: [[0.6, 1.9], [0.85, 1.75], [1.1, 1.6], [1.35, 1.45], [1.6, 1.3], [1.85, 1.15], [2.1, 1.0]]
  initial_heading: [1.0, 1.0]
graph: {kind: complete}
vehicle: {kind: integrator}
controller:
  mission: {kind: source_seeking, k1: 1.0}
  perception: {epsilon: 0.01}
run: {dt_s: 0.01, duration_s: 10.0}
criteria: {kind: source_seeking, goal_radius_m: 0.25, max_final_distance_m: 1.5}
