"""Simulation and hardware-in-the-loop: fields, graphs, vehicle models, the lockstep simulator, SITL vehicles."""
