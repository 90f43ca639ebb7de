"""``swarm warmup``: compile the numba code now, not at the first run (onboard/warmup.py)."""

from __future__ import annotations

import click


@click.command("warmup")
@click.option(
    "--only",
    "only",
    multiple=True,
    metavar="UNIT",
    help="warm only this unit (core, safety, simulator, threaded); repeatable",
)
def warmup_command(only: tuple[str, ...]) -> None:
    """Compile the core, the safety filter and the simulator (and its threaded loops, for
    swarms of hundreds) ahead of their first use."""
    from onboard.warmup import registered, warm_up

    known = registered()
    unknown = sorted(set(only) - set(known))
    if unknown:
        raise click.UsageError(
            f"unknown unit(s) {', '.join(unknown)}; installed: {', '.join(known)}"
        )
    # Every unit, those compiled only on demand too (the threaded simulator).
    results = warm_up(only or list(known), report=click.echo, quiet_when_warm=False)
    cold = [r for r in results if r.state_before != "warm"]
    click.echo(
        f"{len(results)} units ready ({len(cold)} compiled now): the next runs start "
        "without compiling"
    )
