# The strategy against the baselines of docs/baselines.md, across reading noise and swarm size:
# does active perception keep up with gradient descent on the true gradient (oracle), on a
# least-squares gradient from the neighbours' readings (cooperative) and with extremum seeking,
# as the readings get noisier and the swarm smaller or larger?
# baseline_convex: point agents dropped at random (the seed) in a 0.6 m disc 2.5 m from the
# source of the convex field, complete graph, heading towards the source, no speed limit; each
# strategy with its defaults (docs/baselines.md). Strategy x relative reading noise 0-20 % x
# 3, 5 or 10 agents, 10 seeds per point; a seed gives every strategy the same start and the
# same noise draws. The 5-agent, noise-free points are docs/baselines.md's first table.
#
#     swarm sweep configs/studies/baselines_convex.yaml --out logs/studies/baselines_convex
#     python benchmarks/study_figures.py baselines logs/studies/baselines_convex
#
# 480 runs, about 5 min on 2 workers. Results: docs/studies/README.md.
name: baselines_convex
scenario: configs/scenarios/baseline_convex.yaml
seeds: 10
grid:
  controller.strategy: [active_perception, oracle_gradient, cooperative_gradient, extremum_seeking]
  sensing.light_noise_relative: [0.0, 0.05, 0.1, 0.2]
  swarm.random.count: [3, 5, 10]
