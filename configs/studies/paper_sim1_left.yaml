# The paper's Fig. Sim1 (left) (4 agents, complete graph, convex field) with spread over
# starts: how often, and how fast, does configs/scenarios/sim1_left.yaml succeed when the
# start is drawn at random instead of the paper's? Each seed draws the positions (a 0.6 m
# disc around the paper's start) and the initial heading, uniformly on the circle. 40 seeds.
# One of the ten paper_* specs; benchmarks/study_figures.py paper draws them together.
#
#     swarm sweep configs/studies/paper_sim1_left.yaml --out logs/studies/paper_sim1_left
#     python benchmarks/study_figures.py paper logs/studies  # once all ten are done
#
# 40 runs, under a minute on 2 workers. Results: docs/studies/README.md.
name: paper_sim1_left
scenario: configs/scenarios/sim1_left.yaml
seeds: 40
set:
  swarm.positions_m: null
  swarm.random: {count: 4, center_m: [1.8, 1.9], radius_m: 0.6, min_separation_m: 0.2}
  swarm.initial_heading_random: true
