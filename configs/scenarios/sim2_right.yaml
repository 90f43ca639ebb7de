# Paper Fig. Sim2 (right): 20 agents, incomplete graph (each agent sees the 4 listed next to it
# in a ring), with the q-formation term of eq:controllawmodified keeping the swarm together.
name: sim2_right
description: 20 agents, incomplete graph, formation along q, convex field
paper_figure: Sim2 (right)
seed: 3
field: {kind: convex}
swarm:
  random: {count: 20, center_m: [2.0, 2.0], radius_m: 0.8, min_separation_m: 0.12}
  initial_heading: [-1.0, -1.0]
graph: {kind: knn, k: 4}
vehicle: {kind: integrator}
controller:
  mission: {kind: source_seeking, k1: 1.0}
  formation: {gain: 0.5, spacing_m: 0.3, axes: [q]}
run: {dt_s: 0.01, duration_s: 15.0}
criteria: {kind: source_seeking, goal_radius_m: 0.3, max_final_distance_m: 1.0}
