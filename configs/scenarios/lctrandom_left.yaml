# Paper Fig. SimLCTrandom (left): 10 agents, static incomplete graph, convex field, z^d = 2.
name: lctrandom_left
description: level curve z = 2, 10 agents, static incomplete graph, convex field
paper_figure: SimLCTrandom (left)
seed: 1
field: {kind: convex}
swarm:
  random: {count: 10, center_m: [1.0, 0.5], radius_m: 0.4, min_separation_m: 0.1}
  initial_heading: [-1.0, -0.5]
graph:
  kind: edges
  edges: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 9], [0, 5], [2, 7], [4, 9]]
vehicle: {kind: integrator}
controller:
  mission: {kind: level_curve, z_desired: 2.0, k1: 2.0, k2: 0.5}
run: {dt_s: 0.01, duration_s: 30.0}
criteria: {kind: level_curve, max_level_curve_mae: 0.3}
