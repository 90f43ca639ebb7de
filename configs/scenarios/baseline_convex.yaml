# An easy source-seeking scenario on which every strategy, the paper's and each baseline of
# docs/baselines.md, reaches the source: 5 point agents (single integrators) dropped in a
# 0.6 m disc about 2.5 m from the source of the convex field, complete graph, no noise, no
# speed limit: the paper's setting (with a 1 m/s limit the strategy's saturated swarm misses
# the source from 4 of these 10 starts; docs/baselines.md).
# Select a baseline with --set controller.strategy=oracle_gradient (or cooperative_gradient,
# extremum_seeking); the seed draws the start (seeds 0-9 in docs/baselines.md).
name: baseline_convex
description: 5 agents, random start, complete graph, convex field, every strategy succeeds
seed: 0
field: {kind: convex}
swarm:
  random: {count: 5, center_m: [2.0, 1.5], radius_m: 0.6, min_separation_m: 0.25}
  initial_heading: [-1.0, -1.0]
graph: {kind: complete}
vehicle: {kind: integrator}
controller:
  mission: {kind: source_seeking, k1: 1.0}
run: {dt_s: 0.01, duration_s: 40.0}
criteria: {kind: source_seeking, goal_radius_m: 0.3, max_time_to_goal_s: 30.0}
