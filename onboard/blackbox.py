"""The robot's black box: every control step's inputs and decisions, in a local MCAP file.

It holds what is needed to re-execute the run offline (onboard.reexecute): the controller's
parameters and initial heading (channel ``/<robot>/config``, once), and per control step
(``/<robot>/tick``) the raw light reading, the neighbours' offsets exactly as the core took
them (with ids and ages), the own pose from the autopilot, the filter state, the body frame,
the core's setpoint, what was sent (velocity or which hold), the autopilot status, the loop
rate and overruns. Published poses, telemetry and health events are logged as the wire
messages they were (``/<robot>/pose``, ``/telemetry``, ``/event``).

Floats are written as JSON numbers with Python's shortest round-trip repr, so a re-executed
core sees bit-identical inputs. NaN and infinities (not JSON) are written as null.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields
from typing import TYPE_CHECKING, Any, Final

from onboard.core import CoreParams, FilterParams, flag_names

if TYPE_CHECKING:
    from onboard.agent import TickRecord

BLACKBOX_PREFIX: Final = "blackbox-"
"""A robot's black box is ``blackbox-<robot_id>_NNNN.mcap`` in ``blackbox.directory``
(drivers.mcap_log.rotation numbers the parts), beside its ``mavlink-<robot_id>_NNNN.tlog``."""


def blackbox_stem(robot_id: str) -> str:
    """The file stem of a robot's black box: its parts are ``<stem>_0000.mcap``, ..."""
    return f"{BLACKBOX_PREFIX}{robot_id}"


TICK_TOPIC: Final = "tick"
CONFIG_TOPIC: Final = "config"
BLACKBOX_VERSION: Final = 1

_NUMBER = {"type": ["number", "null"]}
_PAIR = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}

TICK_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "swarm_seek.BlackBoxTick",
    "type": "object",
    "required": ["version", "robot_id", "t_s", "dt_s", "reading", "neighbours", "core", "sent"],
    "properties": {
        "version": {"type": "integer"},
        "robot_id": {"type": "string"},
        "t_s": {"type": "number", "description": "agent monotonic clock [s]"},
        "dt_s": {"type": "number", "description": "control period the core used [s]"},
        "reading": {
            "type": "object",
            "properties": {
                "lux": _NUMBER,
                "status": {"type": "string"},
                "timestamp_s": {"type": "number"},
            },
        },
        "own_pose": {"type": ["object", "null"]},
        "neighbours": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "robot_id": {"type": "string"},
                    "north_m": {"type": "number"},
                    "east_m": {"type": "number"},
                    "age_s": {"type": "number"},
                },
            },
        },
        "core": {
            "type": "object",
            "description": "TickOutput of onboard.core for this agent",
            "properties": {
                "setpoint": _PAIR,
                "z_measured": _NUMBER,
                "z_estimate": _NUMBER,
                "q_hat": _PAIR,
                "n_hat": _PAIR,
                "lambda_q": _NUMBER,
                "lambda_n": _NUMBER,
                "flags": {"type": "array"},
            },
        },
        "sent": {"type": "string"},
        "setpoint_sent": _PAIR,
        "autopilot": {"type": "object"},
        "loop_rate_hz": {"type": "number"},
        "deadline_overruns": {"type": "integer"},
        "core_started": {
            "type": "boolean",
            "description": "the mission's fresh core began with this step",
        },
        "safety": {
            "type": ["object", "null"],
            "description": "the safety filter's view (onboard.safety): flags in force, the "
            "nearest tracked robot, the fence clearance (negative outside), "
            "robots considered; null without a filter",
            "properties": {
                "flags": {"type": "array"},
                "nearest_robot_m": _NUMBER,
                "fence_clearance_m": _NUMBER,
                "robots_considered": {"type": "integer"},
            },
        },
    },
}

CONFIG_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "swarm_seek.BlackBoxConfig",
    "type": "object",
    "required": ["version", "robot_id", "core_params", "initial_heading"],
}


def _num(value: float) -> float | None:
    return value if math.isfinite(value) else None


def core_params_to_json(params: CoreParams) -> dict[str, Any]:
    return asdict(params)


def core_params_from_json(document: dict[str, Any]) -> CoreParams:
    """The parameters a black box recorded, every one of them: a key missing from an older
    black box is an error (ValueError), never filled from today's defaults, which would
    re-execute the robot with a parameter (a filter, an epsilon) it never had."""
    values = dict(document)
    missing = sorted({f.name for f in fields(CoreParams)} - values.keys())
    if missing:
        raise ValueError(
            f"core_params lacks {', '.join(missing)} (an older black box?): "
            "the parameters the robot ran with are not all known"
        )
    if values["filter"] is not None:
        values["filter"] = FilterParams(**values["filter"])
    values["formation_axes"] = tuple(values["formation_axes"])
    return CoreParams(**values)


def config_record(
    robot_id: str, params: CoreParams, heading: tuple[float, float], control_hz: float
) -> dict[str, Any]:
    return {
        "version": BLACKBOX_VERSION,
        "robot_id": robot_id,
        "core_params": core_params_to_json(params),
        "initial_heading": list(heading),
        "control_hz": control_hz,
    }


def tick_record(robot_id: str, record: TickRecord) -> dict[str, Any]:
    out, ap = record.output, record.autopilot
    pose = record.own_pose
    return {
        "version": BLACKBOX_VERSION,
        "robot_id": robot_id,
        "t_s": record.t_s,
        "dt_s": record.dt_s,
        "reading": {
            "lux": _num(record.reading.lux),
            "status": record.reading.status,
            "timestamp_s": record.reading.timestamp_s,
        },
        # Explicit dicts, not dataclasses.asdict (a deep copy): this runs every control tick.
        "own_pose": None
        if pose is None
        else {
            "north_m": pose.north_m,
            "east_m": pose.east_m,
            "vn_mps": pose.vn_mps,
            "ve_mps": pose.ve_mps,
            "timestamp_s": pose.timestamp_s,
        },
        "neighbours": [
            {"robot_id": n.robot_id, "north_m": n.north_m, "east_m": n.east_m, "age_s": n.age_s}
            for n in record.neighbours
        ],
        "core": {
            "setpoint": [float(out.setpoint[0, 0]), float(out.setpoint[0, 1])],
            "z_measured": _num(float(out.z_measured[0])),
            "z_estimate": out.estimate(0),  # null until the filter has an estimate
            "q_hat": [float(out.q_hat[0, 0]), float(out.q_hat[0, 1])],
            "n_hat": [float(out.n_hat[0, 0]), float(out.n_hat[0, 1])],
            "lambda_q": _num(float(out.lambda_q[0])),
            "lambda_n": _num(float(out.lambda_n[0])),
            "flags": flag_names(int(out.flags[0])),
        },
        "sent": record.sent,
        "setpoint_sent": list(record.setpoint_sent),
        "autopilot": {
            "link_state": ap.link_state,
            "link_age_s": ap.link_age_s,
            "mode": ap.mode,
            "armed": ap.armed,
            "in_control": ap.in_control,
        },
        "loop_rate_hz": record.loop_rate_hz,
        "deadline_overruns": record.deadline_overruns,
        "core_started": record.core_started,
        "safety": None
        if record.safety is None
        else {
            "flags": list(record.safety.flags),
            "nearest_robot_m": record.safety.nearest_robot_m,
            "fence_clearance_m": record.safety.fence_clearance_m,
            "robots_considered": record.safety.robots_considered,
        },
    }


def schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, sort_keys=True).encode()
