# The paper's Fig. SimLCTrandom (right) (level curve z = 2, 10 agents, dynamic 3-nearest
# graph, convex field) with spread over starts: how often, and how fast, does
# configs/scenarios/lctrandom_right.yaml succeed when the start is drawn at random instead
# of the paper's? Each seed draws the positions (the scenario's own 0.4 m disc) and the
# initial heading, uniformly on the circle. 40 seeds. One of the ten paper_* specs;
# benchmarks/study_figures.py paper draws them together.
#
#     swarm sweep configs/studies/paper_lctrandom_right.yaml --out logs/studies/paper_lctrandom_right
#     python benchmarks/study_figures.py paper logs/studies  # once all ten are done
#
# 40 runs, under a minute on 2 workers. Results: docs/studies/README.md.
name: paper_lctrandom_right
scenario: configs/scenarios/lctrandom_right.yaml
seeds: 40
set:
  swarm.initial_heading_random: true
