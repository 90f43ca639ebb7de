# The paper's Fig. SimLCT7agents (right) (level curve z = 2, 7 agents, line graph, non-
# convex field) with spread over starts: how often, and how fast, does
# configs/scenarios/lct7_right.yaml succeed from other initial headings than the paper's?
# Each seed draws the initial heading, uniformly on the circle; the positions stay the
# paper's, since the line graph joins agents by their index: random positions would join
# agents drawn far apart (a first run of this study with random positions: see
# docs/studies/README.md). The scenario has no noise, so the heading is all a seed changes.
# 40 seeds. One of the ten paper_* specs; benchmarks/study_figures.py paper draws them
# together.
#
#     swarm sweep configs/studies/paper_lct7_right.yaml --out logs/studies/paper_lct7_right
#     python benchmarks/study_figures.py paper logs/studies  # once all ten are done
#
# 40 runs, under a minute on 2 workers. Results: docs/studies/README.md.
name: paper_lct7_right
scenario: configs/scenarios/lct7_right.yaml
seeds: 40
set:
  swarm.initial_heading_random: true
