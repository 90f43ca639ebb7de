# Robustness map of ground_arena: for which reading noise, dropout rate and position noise do
# the 4 differential-drive robots still reach the source of the virtual convex field (success
# >= 95 %)? Once from the scenario's own start, once from random starts and headings.
# Reading noise 0-20 % (relative, on the field value each robot reads) x dropouts 0-40 % x
# overhead-tracking position noise 0-5 cm, x two starts: `swarm` = the scenario's fixed start
# (the seed draws only the sensing noise), or a random start (the seed also draws the 4
# positions, uniformly in a 0.45 m disc in the arena's west half, 0.17 m apart as the safety
# filter keeps them, and the initial heading, uniformly on the circle; the yaw follows it).
# 20 seeds per point. No filter, as in the scenario.
#
#     swarm sweep configs/studies/robustness_ground_arena.yaml --out logs/studies/robustness_ground_arena
#     python benchmarks/study_figures.py robustness logs/studies/robustness_ground_arena
#
# 1440 runs, about 5 min on 2 workers. Results: docs/studies/README.md.
name: robustness_ground_arena
scenario: configs/scenarios/ground_arena.yaml
seeds: 20
grid:
  swarm:
    - {positions_m: [[-1.2, -0.2], [-1.05, -0.45], [-1.2, -0.7], [-1.05, -0.95]], initial_heading: [1.0, 0.2]}
    - {random: {count: 4, center_m: [-0.9, -0.4], radius_m: 0.45, min_separation_m: 0.17}, initial_heading_random: true}
  sensing.light_noise_relative: [0.0, 0.05, 0.1, 0.2]
  sensing.dropout_probability: [0.0, 0.2, 0.4]
  sensing.position_noise_m: [0.0, 0.025, 0.05]
