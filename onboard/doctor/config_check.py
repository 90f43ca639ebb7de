"""Doctor check: the robot's config loads, and what only makes sense together is consistent.

The schema (onboard.agent_config) already names the key of every problem; here we add the
cross-section rules a schema cannot see without the profile, e.g. a ``start.mode`` the
autopilot does not have, which would leave the agent holding forever with no error.
"""

from __future__ import annotations

from pathlib import Path

from onboard.agent_config import AgentConfig, load_agent_config
from onboard.config import ConfigError
from onboard.doctor.report import CheckResult, failed, passed

CHECK = "config"


def check_config(path: Path, overrides: list[str]) -> tuple[CheckResult, AgentConfig | None]:
    """Load and validate; the config is None when it does not load (later checks skip)."""
    try:
        config = load_agent_config(path, overrides)
    except ConfigError as exc:
        return failed(
            CHECK,
            f"{path} does not load ({len(exc.problems)} problem(s))",
            "correct the key(s) named above (regenerate it with `swarm deploy render` if it "
            "came from the inventory)",
            exc.problems,
        ), None
    problems = consistency_problems(config)
    if problems:
        return failed(
            CHECK, f"{path} loads but is inconsistent", "correct the key(s) named", problems
        ), config
    profile = config.autopilot.autopilot_profile
    return passed(
        CHECK,
        f"{path}: robot {config.robot_id}, profile {profile.name}, sensor "
        f"{getattr(config.light_sensor, 'kind', '?')}, start trigger {config.start.trigger}",
    ), config


def consistency_problems(config: AgentConfig) -> list[str]:
    """Rules across sections, each naming the key."""
    problems: list[str] = []
    profile = config.autopilot.autopilot_profile
    if config.start.trigger == "mode" and config.start.mode not in profile.modes:
        problems.append(
            f"start.mode: {config.start.mode!r} is not a {profile.name} mode "
            f"({', '.join(profile.modes)}); the agent would never take control"
        )
    return problems
