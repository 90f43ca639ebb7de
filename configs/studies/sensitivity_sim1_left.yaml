# Sensitivity of the time to goal to the step dt and to epsilon (the Oja flow runs
# tau = dt/epsilon per step, eq:fastoriginal) in the paper's setting: sim1_left (4 point agents,
# complete graph, convex field, no noise) from random starts (the seed draws the 4 positions in
# a 0.6 m disc around the paper's start, 0.2 m apart; heading towards the source as in the
# paper). The paper runs dt = 0.01 s, epsilon = 0.01. 10 seeds per point.
#
#     swarm sweep configs/studies/sensitivity_sim1_left.yaml --out logs/studies/sensitivity_sim1_left
#     python benchmarks/study_figures.py sensitivity logs/studies/sensitivity_sim1_left
#
# 240 runs, under a minute on 2 workers. Results: docs/studies/README.md.
name: sensitivity_sim1_left
scenario: configs/scenarios/sim1_left.yaml
seeds: 10
grid:
  run.dt_s: [0.005, 0.01, 0.02, 0.05]
  controller.perception.epsilon: [0.001, 0.003, 0.01, 0.03, 0.1, 0.3]
set:
  swarm.positions_m: null
  swarm.random: {count: 4, center_m: [1.8, 1.9], radius_m: 0.6, min_separation_m: 0.2}
