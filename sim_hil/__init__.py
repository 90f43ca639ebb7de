"""Simulation and hardware-in-the-loop.

Fields, sensing graphs, vehicle models, the lockstep simulator and the SITL vehicles.
"""
