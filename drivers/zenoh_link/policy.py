"""Neighbour policies: which of the visible robots are the agent's neighbours N_i.

The paper runs the strategy over complete graphs, static incomplete graphs and dynamic ones
such as "the 3 closest agents at each instant" (docs/algorithm.md). On robots the graph is what
each agent chooses from the poses it currently receives, so the policy is a small pure
function over those candidates, configured once:

    neighbours: {kind: all}
             or {kind: k_nearest, k: 3, max_range_m: null}
             or {kind: within_range, range_m: 5.0}
             or {kind: explicit, robot_ids: [b2, b3]}

Results are in a deterministic order (by distance then id for k_nearest, by id otherwise),
with ties broken by id, so two runs over the same inputs pick the same neighbours.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Annotated, Literal

from pydantic import Field, field_validator

from drivers.zenoh_link.errors import KeyExprError
from drivers.zenoh_link.keys import validate_id
from onboard.config import StrictModel
from onboard.interfaces import NeighbourOffset


class AllVisible(StrictModel):
    """Every robot whose pose is fresh: the complete graph when all are in reach."""

    kind: Literal["all"] = "all"


class KNearest(StrictModel):
    """The k closest robots (a dynamic incomplete graph), optionally within a range."""

    kind: Literal["k_nearest"] = "k_nearest"
    k: int = Field(ge=1)
    max_range_m: float | None = Field(None, gt=0)


class WithinRange(StrictModel):
    """Every robot closer than ``range_m`` (a disc graph)."""

    kind: Literal["within_range"] = "within_range"
    range_m: float = Field(gt=0)


class ExplicitIds(StrictModel):
    """A fixed list of neighbours (a static incomplete graph such as a line)."""

    kind: Literal["explicit"] = "explicit"
    robot_ids: tuple[str, ...] = Field(min_length=1)

    @field_validator("robot_ids")
    @classmethod
    def _valid_ids(cls, robot_ids: tuple[str, ...]) -> tuple[str, ...]:
        try:
            for robot_id in robot_ids:
                validate_id(robot_id)
        except KeyExprError as exc:
            raise ValueError(exc.reason) from None
        if len(set(robot_ids)) != len(robot_ids):
            raise ValueError("robot_ids must not repeat")
        return robot_ids


NeighbourPolicy = Annotated[
    AllVisible | KNearest | WithinRange | ExplicitIds, Field(discriminator="kind")
]


def distance_m(offset: NeighbourOffset) -> float:
    return math.hypot(offset.north_m, offset.east_m)


def select_neighbours(
    candidates: Iterable[NeighbourOffset], policy: NeighbourPolicy
) -> list[NeighbourOffset]:
    """N_i under ``policy`` from the visible (fresh) candidates."""
    by_id = sorted(candidates, key=lambda offset: offset.robot_id)
    if isinstance(policy, AllVisible):
        return by_id
    if isinstance(policy, ExplicitIds):
        wanted = set(policy.robot_ids)
        return [offset for offset in by_id if offset.robot_id in wanted]
    if isinstance(policy, WithinRange):
        return [offset for offset in by_id if distance_m(offset) <= policy.range_m]
    in_range = [
        offset
        for offset in by_id
        if policy.max_range_m is None or distance_m(offset) <= policy.max_range_m
    ]
    # sorted() is stable, so equal distances stay in id order.
    return sorted(in_range, key=distance_m)[: policy.k]
