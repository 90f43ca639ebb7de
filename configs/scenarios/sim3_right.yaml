# Paper Fig. Sim3 (right): as Sim3 (left) but with spacing kept along q and n (v_i,q + v_i,n);
# the smaller λq − λn makes n turn faster (eq:ndot6complete22), so the swarm reaches the source
# sooner from the same start.
name: sim3_right
description: 6 agents, complete graph, non-convex field, formation along q and n
paper_figure: Sim3 (right)
seed: 4
field: {kind: nonconvex}
swarm:
  positions_m: [[2.5, 2.0], [2.8, 2.0], [3.1, 2.0], [3.4, 2.0], [3.7, 2.0], [4.0, 2.0]]
  initial_heading: [0.0, -1.0]
graph: {kind: complete}
vehicle: {kind: integrator}
controller:
  mission: {kind: source_seeking, k1: 1.0}
  formation: {gain: 0.5, spacing_m: 2.0, axes: [q, n]}
run: {dt_s: 0.01, duration_s: 40.0}
criteria: {kind: source_seeking, goal_radius_m: 0.5}
