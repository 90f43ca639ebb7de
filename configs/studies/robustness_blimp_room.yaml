# Robustness map of blimp_room: for which light noise, dropout rate and position noise do the
# 4 blimps still reach the lamp (success >= 95 %)? Once from the scenario's own start, once
# from random starts and headings.
# Light noise 0-20 % (relative) x dropouts 0-40 % x motion-capture position noise 0-5 cm, x two
# starts: `swarm` = the scenario's fixed start (the seed draws only the sensing noise), or a
# random start (the seed also draws the 4 positions, uniformly in a 0.6 m disc in the room's
# south-west corner, 0.5 m apart as the safety filter keeps them, and the initial heading,
# uniformly on the circle). 20 seeds per point. The Kalman filter keeps the scenario's
# relative_noise 0.05 at every noise level.
#
#     swarm sweep configs/studies/robustness_blimp_room.yaml --out logs/studies/robustness_blimp_room
#     python benchmarks/study_figures.py robustness logs/studies/robustness_blimp_room
#
# 1440 runs, about 7 min on 2 workers. Results: docs/studies/README.md.
name: robustness_blimp_room
scenario: configs/scenarios/blimp_room.yaml
seeds: 20
grid:
  swarm:
    - {positions_m: [[-1.5, -0.7], [-1.3, -1.2], [-1.0, -1.6], [-0.8, -0.9]], initial_heading: [1.0, 0.0]}
    - {random: {count: 4, center_m: [-1.0, -1.0], radius_m: 0.6, min_separation_m: 0.5}, initial_heading_random: true}
  sensing.light_noise_relative: [0.0, 0.05, 0.1, 0.2]
  sensing.dropout_probability: [0.0, 0.2, 0.4]
  sensing.position_noise_m: [0.0, 0.025, 0.05]
