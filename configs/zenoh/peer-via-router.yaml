# A robot as a peer that connects to the field router and also listens on its own Wi-Fi
# address, so robots keep exchanging poses directly if the router goes away (gossip tells
# each peer the others' locators).
swarm_id: field
session:
  kind: peer
  listen: [tcp/0.0.0.0:7448]
  connect: [tcp/192.168.1.10:7447]
  gossip: true
  multicast: false
