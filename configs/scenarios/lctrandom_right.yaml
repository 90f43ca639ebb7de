# Paper Fig. SimLCTrandom (right): 10 agents, dynamic graph (each agent's neighbours are its 3
# closest agents at each instant), convex field, z^d = 2.
name: lctrandom_right
description: level curve z = 2, 10 agents, dynamic 3-nearest graph, convex field
paper_figure: SimLCTrandom (right)
seed: 1
field: {kind: convex}
swarm:
  random: {count: 10, center_m: [1.0, 0.5], radius_m: 0.4, min_separation_m: 0.1}
  initial_heading: [-1.0, -0.5]
graph: {kind: knn, k: 3}
vehicle: {kind: integrator}
controller:
  mission: {kind: level_curve, z_desired: 2.0, k1: 2.0, k2: 0.5}
run: {dt_s: 0.01, duration_s: 30.0}
criteria: {kind: level_curve, max_level_curve_mae: 0.3}
