# Paper Fig. Sim2 (left): 8 agents, static incomplete graph, no formation term: each agent has
# its own body frame; the swarm still reaches the source but disperses.
name: sim2_left
description: 8 agents, incomplete graph, no formation, convex field
paper_figure: Sim2 (left)
seed: 2
field: {kind: convex}
swarm:
  positions_m: [[1.0, 2.4], [1.4, 2.1], [1.8, 2.4], [2.2, 2.1], [1.2, 1.7], [1.6, 1.4], [2.0, 1.7], [2.4, 1.4]]
  initial_heading: [-1.0, -1.0]
graph:
  kind: edges
  edges: [[0, 1], [1, 2], [2, 3], [0, 4], [1, 5], [2, 6], [3, 7], [4, 5], [5, 6], [6, 7]]
vehicle: {kind: integrator}
controller:
  mission: {kind: source_seeking, k1: 1.0}
run: {dt_s: 0.01, duration_s: 10.0}
criteria: {kind: source_seeking, goal_radius_m: 0.5}
