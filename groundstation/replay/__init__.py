"""Replay of recorded runs: read and merge MCAP files, summarise, plot, export, re-publish.

One module per concept: ``recording`` reads one or more files tolerantly and merges them by
time; ``summary`` computes what a team reads first after a flight; ``plot`` draws the
trajectories; ``rerun_export`` writes an .rrd; ``republish`` puts a run back on Zenoh.
Re-execution of an agent's black box through the core (issue 4, point 11) belongs here as
``reexecution`` and consumes the same merged records.
"""
