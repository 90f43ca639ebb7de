# The paper's Fig. Sim3 (right) (6 agents, complete graph, non-convex field, formation along
# q and n) with spread over starts: how often, and how fast, does
# configs/scenarios/sim3_right.yaml succeed when the start is drawn at random instead of the
# paper's? Each seed draws the positions (a 0.8 m disc around the paper's start) and the
# initial heading, uniformly on the circle. 40 seeds. One of the ten paper_* specs;
# benchmarks/study_figures.py paper draws them together.
#
#     swarm sweep configs/studies/paper_sim3_right.yaml --out logs/studies/paper_sim3_right
#     python benchmarks/study_figures.py paper logs/studies  # once all ten are done
#
# 40 runs, under a minute on 2 workers. Results: docs/studies/README.md.
name: paper_sim3_right
scenario: configs/scenarios/sim3_right.yaml
seeds: 40
set:
  swarm.positions_m: null
  swarm.random: {count: 6, center_m: [3.25, 2.0], radius_m: 0.8, min_separation_m: 0.2}
  swarm.initial_heading_random: true
