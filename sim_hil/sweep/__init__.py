"""Parameter sweeps: many lockstep runs of one scenario, over a grid, random draws and seeds.

``swarm sweep SPEC.yaml --out DIR`` (sim_hil.sweep.cli) expands a spec (sim_hil.sweep.spec)
into runs, runs them in worker processes or on a Dask cluster (sim_hil.sweep.executors),
appends each finished run's row to DIR/results.csv as it completes so a killed sweep resumes
(sim_hil.sweep.journal), and writes DIR/report.md with its figures (sim_hil.sweep.report).
docs/sweeps.md documents the spec, the executors, resuming and the columns.

Nothing heavy is imported here: ``swarm --help`` loads the command's module.
"""
