"""Doctor check: what the robot's safety filter will keep, from its config (no hardware).

The safety filter (docs/safety.md) keeps ``safety.min_separation_m`` (plus its buffer) from
every other robot and the robot ``fence_margin_m`` inside the arena. Each piece that is
missing is flown without: the filter off, no separation, no arena (no fence), or a blimp
with no ``response_time_s`` (the barriers then assume a vehicle that stops at once, which a
blimp's 1.5 s velocity loop does not). None stops a flight, so each is a WARN with its fix.
"""

from __future__ import annotations

from onboard.agent_config import AgentConfig
from onboard.doctor.report import CheckResult, passed, warned

CHECK = "safety_filter"


def check_safety(config: AgentConfig) -> CheckResult:
    safety = config.safety
    if not safety.filter:
        return warned(
            CHECK,
            "safety filter off (safety.filter: false): nothing keeps this "
            "robot apart from the others or inside the room",
            "remove safety.filter: false (it is for measuring, not for flying)",
        )
    missing: list[str] = []
    if safety.min_separation_m is None:
        missing.append("no safety.min_separation_m: it keeps no distance from other robots")
    if config.arena is None:
        missing.append("no arena: it has no fence to keep the robot inside")
    lag = safety.response_time_s
    if config.vehicle_kind == "blimp" and not lag:
        missing.append(
            "a blimp without safety.response_time_s: the barriers assume it stops "
            "at once (a blimp's velocity loop takes about 1.5 s)"
        )
    if missing:
        return warned(
            CHECK,
            "the safety filter runs with gaps",
            "set the keys named "
            "(docs/safety.md; `swarm deploy render` writes them from the inventory)",
            missing,
        )
    keep = safety.min_separation_m + safety.separation_buffer_m  # type: ignore[operator]
    return passed(
        CHECK,
        f"keeps {keep:g} m from every robot, {safety.fence_margin_m:g} m "
        f"inside the arena, {safety.breach_action} on a breach",
    )
