# The paper's Fig. SimLCTrandom (left) (level curve z = 2, 10 agents, static incomplete
# graph, convex field) with spread over starts: how often, and how fast, does
# configs/scenarios/lctrandom_left.yaml succeed when the start is drawn at random instead of
# the paper's? Each seed draws the positions (the scenario's own 0.4 m disc) and the initial
# heading, uniformly on the circle. 40 seeds. One of the ten paper_* specs;
# benchmarks/study_figures.py paper draws them together.
#
#     swarm sweep configs/studies/paper_lctrandom_left.yaml --out logs/studies/paper_lctrandom_left
#     python benchmarks/study_figures.py paper logs/studies  # once all ten are done
#
# 40 runs, under a minute on 2 workers. Results: docs/studies/README.md.
name: paper_lctrandom_left
scenario: configs/scenarios/lctrandom_left.yaml
seeds: 40
set:
  swarm.initial_heading_random: true
