# Paper Fig. Sim3 (left): 6 agents, complete graph, non-convex field, formation along q only.
name: sim3_left
description: 6 agents, complete graph, non-convex field, formation along q
paper_figure: Sim3 (left)
seed: 4
field: {kind: nonconvex}
swarm:
  positions_m: [[2.5, 2.0], [2.8, 2.0], [3.1, 2.0], [3.4, 2.0], [3.7, 2.0], [4.0, 2.0]]
  initial_heading: [0.0, -1.0]
graph: {kind: complete}
vehicle: {kind: integrator}
controller:
  mission: {kind: source_seeking, k1: 1.0}
  formation: {gain: 0.5, spacing_m: 2.0, axes: [q]}
run: {dt_s: 0.01, duration_s: 40.0}
criteria: {kind: source_seeking, goal_radius_m: 0.5}
