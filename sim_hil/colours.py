"""One colour convention for every view of a swarm: the PNG figures, rerun, Foxglove.

n̂ (the direction the strategy moves along) red, q̂ (the principal axis) blue, the field z on
viridis, the source black, robots from a qualitative map in a fixed order (robot i is the
same colour in every figure of a run).
"""

from __future__ import annotations

N_HAT_RGB = (230, 60, 60)
Q_HAT_RGB = (60, 120, 230)
N_HAT = tuple(c / 255 for c in N_HAT_RGB)
Q_HAT = tuple(c / 255 for c in Q_HAT_RGB)
SOURCE = "k"
SOURCE_RGB = (0, 0, 0)  # SOURCE, "k"
GRAPH_RGB = (150, 150, 150)  # the neighbour graph
FENCE_RGB = (240, 160, 40)  # the room's fence
FIELD_COLORMAP = "viridis"
ROBOT_COLORMAP = "tab10"
