# Sensitivity of the time to goal to the step dt and to epsilon (the Oja flow runs
# tau = dt/epsilon per step, eq:fastoriginal) on blimp_room, from its fixed start; the seed
# draws the sensing noise (5 % light noise, 20 % dropouts, 2 cm position noise). The scenario
# runs at dt = 0.05 s (the agents' 20 Hz) with epsilon = 0.01. 10 seeds per point.
#
#     swarm sweep configs/studies/sensitivity_blimp_room.yaml --out logs/studies/sensitivity_blimp_room
#     python benchmarks/study_figures.py sensitivity logs/studies/sensitivity_blimp_room
#
# 240 runs, about 2 min on 2 workers. Results: docs/studies/README.md.
name: sensitivity_blimp_room
scenario: configs/scenarios/blimp_room.yaml
seeds: 10
grid:
  run.dt_s: [0.01, 0.02, 0.05, 0.1]
  controller.perception.epsilon: [0.001, 0.003, 0.01, 0.03, 0.1, 0.3]
