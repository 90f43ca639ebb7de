"""Optional dependencies by the extra that installs them (pyproject.toml), and what to say
when one is missing: a robot installs the agent's dependencies and ``robot`` only, so the
ground station's, the simulator's and the plots' modules are absent there."""

from __future__ import annotations

import importlib.util

import click

EXTRA_OF_MODULE: dict[str, str] = {
    "rerun": "station",
    "foxglove": "station",
    "matplotlib": "station",
    "scipy": "station",
    "smbus2": "robot",
    "serial": "robot",
    "motioncapture": "robot",
    "dask": "dask",
    "distributed": "dask",
}
"""Optional dependencies by the extra (pyproject.toml) that installs them: a robot installs
the agent's dependencies and ``robot`` only, so the ground station's are absent there."""


def missing_extra_message(error: ImportError) -> str | None:
    """What to install when ``error`` is an optional dependency missing, else None."""
    module = (error.name or "").split(".")[0]
    extra = EXTRA_OF_MODULE.get(module)
    if extra is None:
        return None
    return (
        f"{module} is not installed: it comes with the {extra!r} extra "
        f"(in a checkout: pip install -e '.[{extra}]')"
    )


def require_extras(command: str, *modules: str) -> None:
    """Refuse to start ``swarm <command>`` when a module it will need is not installed:
    said before any work, not after a run whose outputs it could not write."""
    for module in modules:
        if importlib.util.find_spec(module) is None:
            why = missing_extra_message(ModuleNotFoundError(name=module))
            raise click.UsageError(f"swarm {command} cannot run here: {why or module}")
