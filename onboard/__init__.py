"""Onboard agent: the pure core (onboard.core), its config and the agent runtime."""
