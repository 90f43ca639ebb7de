# A robot (or the ground station) as a client of the field router in router.json5.
# Opening fails at once if no router answers, so a misconfigured robot stops at start-up.
swarm_id: field
session:
  kind: client
  connect: [tcp/192.168.1.10:7447]
block_timeout_s: 0.5
