# Paper Fig. SimLCT7agents (right): the same in the non-convex field.
name: lct7_right
description: level curve z = 2, 7 agents, line graph, non-convex field
paper_figure: SimLCT7agents (right)
seed: 5
field: {kind: nonconvex}
swarm:
  positions_m: [[0.2, 0.0], [0.4, 0.0], [0.6, 0.0], [0.8, 0.0], [1.0, 0.0], [1.2, 0.0], [1.4, 0.0]]
  initial_heading: [0.0, 1.0]
graph: {kind: line}
vehicle: {kind: integrator}
controller:
  mission: {kind: level_curve, z_desired: 2.0, k1: 2.0, k2: 0.5}
run: {dt_s: 0.01, duration_s: 30.0}
criteria: {kind: level_curve, max_level_curve_mae: 0.3}
