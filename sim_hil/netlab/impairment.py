"""What the lab's network does to a packet: netem's ``delay D J loss L%``, in userspace.

Pure and deterministic: the caller gives the time and a seeded random source, so the same
seed and the same arrivals give the same drops and the same release times. No I/O, no
clock (the forwarder, sim_hil/netlab/forwarder.py, brings both).

The semantics are netem's defaults: each packet is dropped independently with probability
L; a packet that is not dropped is released D + uniform(-J, +J) after it was offered.
Packets released out of the order they were offered in are reordered, as netem's
time-sorted queue reorders them.
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    RandomSource = random.Random | np.random.Generator
else:
    RandomSource = random.Random

Destination = int | str


@dataclass(frozen=True)
class Impairment:
    """One direction of a link: mean one-way delay, its uniform jitter, the loss probability."""

    delay_s: float
    jitter_s: float
    loss: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.delay_s) or self.delay_s < 0:
            raise ValueError(f"delay_s: {self.delay_s!r} must be a finite number >= 0")
        # A jitter larger than the delay would release packets before they were sent.
        if not math.isfinite(self.jitter_s) or not 0 <= self.jitter_s <= self.delay_s:
            raise ValueError(
                f"jitter_s: {self.jitter_s!r} must be between 0 and the delay ({self.delay_s!r})"
            )
        # A loss of 1 would be no network at all; a lab for that needs no forwarder.
        if not math.isfinite(self.loss) or not 0 <= self.loss < 1:
            raise ValueError(f"loss: {self.loss!r} must be in [0, 1)")

    @classmethod
    def from_netem(cls, delay_ms: float, jitter_ms: float, loss_percent: float) -> Impairment:
        """The impairment netem's ``delay {delay_ms}ms {jitter_ms}ms loss {loss_percent}%``
        means."""
        return cls(delay_ms / 1000.0, jitter_ms / 1000.0, loss_percent / 100.0)

    @property
    def netem(self) -> str:
        """The same impairment as netem's arguments (for humans: docs, status lines)."""
        return (
            f"delay {self.delay_s * 1000:g}ms {self.jitter_s * 1000:g}ms loss {self.loss * 100:g}%"
        )


DEFAULT_IMPAIRMENT = Impairment(delay_s=0.050, jitter_s=0.010, loss=0.05)
"""A busy Wi-Fi link between robots and the ground station: 50 ms ± 10 ms, 5 % loss."""


@dataclass
class DelayLine:
    """Packets in flight on one impaired link, held until their release time.

    ``offer`` decides a packet's fate once (dropped, or when it comes out); ``due`` hands
    back the packets whose time has come, earliest release first.
    """

    impairment: Impairment
    rng: RandomSource
    offered: int = 0
    dropped: int = 0
    delivered: int = 0
    # (release time, arrival sequence, destination, packet): the sequence breaks ties in
    # arrival order and keeps the heap from ever comparing destinations or packets.
    _queue: list[tuple[float, int, Destination, bytes]] = field(default_factory=list, repr=False)
    _sequence: itertools.count[int] = field(default_factory=itertools.count, repr=False)

    def offer(self, packet: bytes, destination: Destination, now_s: float) -> bool:
        """Take a packet sent at ``now_s``; False when the link drops it."""
        self.offered += 1
        impairment = self.impairment
        # Two draws per packet whatever its fate, so a change of loss or jitter does not
        # shift the random stream of the packets after it.
        lost = float(self.rng.random()) < impairment.loss
        offset_s = float(self.rng.uniform(-impairment.jitter_s, impairment.jitter_s))
        if lost:
            self.dropped += 1
            return False
        delay_s = impairment.delay_s + offset_s
        heapq.heappush(self._queue, (now_s + delay_s, next(self._sequence), destination, packet))
        return True

    def due(self, now_s: float) -> list[tuple[Destination, bytes]]:
        """The packets released at or before ``now_s``, in release order; they leave the line."""
        released: list[tuple[Destination, bytes]] = []
        queue = self._queue
        while queue and queue[0][0] <= now_s:
            _, _, destination, packet = heapq.heappop(queue)
            released.append((destination, packet))
        self.delivered += len(released)
        return released

    def next_release_s(self) -> float | None:
        """When the next packet comes out; None when nothing is in flight."""
        return self._queue[0][0] if self._queue else None

    @property
    def in_flight(self) -> int:
        """Packets offered, not dropped and not yet due."""
        return len(self._queue)
