"""Ground station: monitors the swarm over Zenoh, never commands it, records MCAP."""
