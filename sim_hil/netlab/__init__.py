"""A swarm across machines, on one Linux machine: network namespaces joined by an impaired
network (docs/netlab.md).

impairment: netem's ``delay D J loss L%`` as a pure delay line; forwarder: the process
carrying the lab's packets through it; lab: making, describing and removing a lab; cli:
``swarm netlab up|status|down``.
"""
