"""The swarm's Zenoh transport: key expressions, wire messages, sessions, pose exchange.

- keys.py, fields.py, messages.py, errors.py: the wire (key expressions, JSON messages and
  their JSON Schemas, the WireError hierarchy), shared by the agents and the ground station.
  They import no Zenoh, so replay and log tools work without it.
- config.py, session.py: how a process joins the network (embedded peer on loopback by
  default; peer, client, router or a raw Zenoh file for deployments).
- publish.py: the agent's pose, liveliness token, and monitoring topics.
- neighbours.py, policy.py: the neighbour tracker (the agent's RelativePositionSource) and
  the neighbour policies.

Everything that uses Zenoh takes a session opened by the caller and is a context manager.
"""
