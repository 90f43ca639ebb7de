# The embedded default: every agent and the ground station on one machine, no router.
# The first process to start holds the rendezvous port on 127.0.0.1; the others listen on
# ephemeral loopback ports, connect to it, and gossip completes the mesh (see
# drivers/zenoh_link/config.py for the measurements behind this choice).
# This is the `zenoh:` section of an agent's or the ground station's config.
swarm_id: lab
session:
  kind: embedded
  rendezvous_port: 7447
block_timeout_s: 0.5
