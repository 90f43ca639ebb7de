# The same router as router.json5, run inside a Python process (e.g. beside the ground
# station) from our own schema. Replace the address with the laptop's Wi-Fi address to
# listen on one interface only.
swarm_id: field
session:
  kind: router
  listen: [tcp/0.0.0.0:7447]
