# The paper's Fig. Sim2 (left) (8 agents, static incomplete graph, no formation, convex
# field) with spread over starts: how often, and how fast, does
# configs/scenarios/sim2_left.yaml succeed from other initial headings than the paper's?
# Each seed draws the initial heading, uniformly on the circle; the positions stay the
# paper's, since the graph's edges joins agents by their index: random positions would join
# agents drawn far apart (a first run of this study with random positions: see
# docs/studies/README.md). The scenario has no noise, so the heading is all a seed changes.
# 40 seeds. One of the ten paper_* specs; benchmarks/study_figures.py paper draws them
# together.
#
#     swarm sweep configs/studies/paper_sim2_left.yaml --out logs/studies/paper_sim2_left
#     python benchmarks/study_figures.py paper logs/studies  # once all ten are done
#
# 40 runs, under a minute on 2 workers. Results: docs/studies/README.md.
name: paper_sim2_left
scenario: configs/scenarios/sim2_left.yaml
seeds: 40
set:
  swarm.initial_heading_random: true
