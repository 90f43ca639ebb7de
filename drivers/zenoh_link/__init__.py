"""The swarm's Zenoh transport: key expressions, wire messages, sessions, pose exchange.

keys.py and messages.py define the wire (used by the agents and the ground station alike)
and import no Zenoh; session.py, pose_exchange.py, neighbours.py and monitoring.py use a
Zenoh session that the caller opens and passes in.
"""
