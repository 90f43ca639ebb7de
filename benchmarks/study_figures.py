"""Figures of the shipped studies (configs/studies/) that a sweep's own report does not draw.

    python benchmarks/study_figures.py robustness logs/studies/robustness_blimp_room
    python benchmarks/study_figures.py starts logs/studies/robustness_blimp_room
    python benchmarks/study_figures.py baselines logs/studies/baselines_convex
    python benchmarks/study_figures.py sensitivity logs/studies/sensitivity_blimp_room
    python benchmarks/study_figures.py paper logs/studies

Each reads the sweep's results.csv (`swarm sweep`, docs/sweeps.md), writes its PNGs next to
it and prints the numbers the study's headline quotes:

- robustness: success_map.png, a map of the success rate over light noise x dropouts, one
  panel per position noise and start (the scenario's own, or random), each cell with its runs,
  successes and 95 % Wilson interval; cells at >= 95 % framed;
- starts: start_angle.png, for the random starts of a robustness study: each start's success
  rate over the noise levels (95 % Wilson interval) against the angle between the swarm's
  initial direction of motion n̂(0) and the direction from its centre to the source;
- baselines: baselines.png, success rate (95 % Wilson interval) and median time to goal
  (quartiles of the runs that reached it) against reading noise, per strategy and swarm size;
- sensitivity: sensitivity.png, median time to goal (quartiles) and success rate (95 % Wilson
  interval) against epsilon, one line per dt;
- paper: paper_figures.png (in DIR/paper_figures/), from every DIR/paper_*/results.csv:
  success rate per panel (95 % Wilson interval), time to goal of the source-seeking panels and
  level-curve error of the level-curve panels, every run a dot.

Success rates and intervals are those of the sweep report (sim_hil.sweep.report).
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
from collections import defaultdict
from collections.abc import Callable, Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only
import matplotlib.pyplot as plt
import numpy as np
import yaml
from matplotlib.axes import Axes
from matplotlib.patches import Rectangle

from sim_hil.plot import save_figure
from sim_hil.sweep.report import wilson_interval

RESULTS = "results.csv"
SUCCESS_TARGET = 0.95
LIGHT, DROPOUT, POSITION = (
    "sensing.light_noise_relative",
    "sensing.dropout_probability",
    "sensing.position_noise_m",
)
PAPER_ORDER = (
    "sim1_left",
    "sim1_right",
    "sim2_left",
    "sim2_right",
    "sim3_left",
    "sim3_right",
    "lct7_left",
    "lct7_right",
    "lctrandom_left",
    "lctrandom_right",
)

Row = dict[str, str]


def read_rows(directory: Path) -> list[Row]:
    with (directory / RESULTS).open(newline="") as stream:
        return list(csv.DictReader(stream))


def successes(rows: Iterable[Row]) -> tuple[int, int]:
    members = list(rows)
    return sum(row["success"] == "True" for row in members), len(members)


def times_to_goal_s(rows: Iterable[Row]) -> list[float]:
    return [float(row["time_to_goal_s"]) for row in rows if row["time_to_goal_s"]]


def group(
    rows: list[Row], key: Callable[[Row], tuple[object, ...]]
) -> dict[tuple[object, ...], list[Row]]:
    groups: dict[tuple[object, ...], list[Row]] = defaultdict(list)
    for row in rows:
        groups[key(row)].append(row)
    return groups


def rate_with_interval(ok: int, runs: int) -> tuple[float, float, float]:
    """(rate, rate - low, high - rate): an errorbar's value and its two half widths."""
    low, high = wilson_interval(ok, runs)
    rate = ok / runs if runs else math.nan
    return rate, max(0.0, rate - low), max(0.0, high - rate)


def quartiles(values: list[float]) -> tuple[float, float, float]:
    """(median, median - q1, q3 - median); NaN for no values."""
    if not values:
        return math.nan, 0.0, 0.0
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return float(median), float(median - q1), float(q3 - median)


# ---------------------------------------------------------------- robustness
def start_label(swarm_yaml: str) -> str:
    return "random start" if "random" in yaml.safe_load(swarm_yaml) else "scenario's start"


def robustness(directory: Path) -> None:
    rows = read_rows(directory)
    cells = group(
        rows,
        lambda r: (start_label(r["swarm"]), float(r[POSITION]), float(r[DROPOUT]), float(r[LIGHT])),
    )
    starts = sorted({start_label(r["swarm"]) for r in rows}, reverse=True)  # scenario's first
    positions = sorted({float(r[POSITION]) for r in rows})
    dropouts = sorted({float(r[DROPOUT]) for r in rows})
    lights = sorted({float(r[LIGHT]) for r in rows})
    fig, axes = plt.subplots(
        len(starts),
        len(positions),
        squeeze=False,
        layout="constrained",
        figsize=(4.2 * len(positions), 3.6 * len(starts)),
    )
    image = None
    for i, start in enumerate(starts):
        print(f"{directory.name}, {start}: cells with success >= {SUCCESS_TARGET:.0%}")
        for j, position in enumerate(positions):
            ax: Axes = axes[i][j]
            grid = np.full((len(dropouts), len(lights)), math.nan)
            for y, dropout in enumerate(dropouts):
                line = []
                for x, light in enumerate(lights):
                    ok, runs = successes(cells.get((start, position, dropout, light), []))
                    if not runs:
                        continue
                    grid[y, x] = ok / runs
                    low, high = wilson_interval(ok, runs)
                    ax.text(
                        x,
                        y,
                        f"{ok}/{runs}\n[{low:.2f}, {high:.2f}]",
                        ha="center",
                        va="center",
                        fontsize=7,
                    )
                    if ok / runs >= SUCCESS_TARGET:
                        ax.add_patch(
                            Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False, lw=2.0, ec="black")
                        )
                    line.append(f"{light:.0%}:{ok}/{runs}")
                print(
                    f"  position {position * 100:.1f} cm, dropouts {dropout:.0%}: "
                    + "  ".join(line)
                )
            image = ax.imshow(
                grid, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto"
            )
            ax.set_xticks(range(len(lights)), [f"{v:.0%}" for v in lights])
            ax.set_yticks(range(len(dropouts)), [f"{v:.0%}" for v in dropouts])
            ax.set_xlabel("light noise (relative)")
            ax.set_ylabel("dropout probability")
            ax.set_title(f"{start}, position noise {position * 100:g} cm", fontsize="medium")
    if image is not None:
        fig.colorbar(
            image, ax=axes, label="success rate (cells: successes/runs, 95 % CI)", shrink=0.8
        )
    fig.suptitle(f"{directory.name}: success rate; framed: >= {SUCCESS_TARGET:.0%}")
    out = directory / "success_map.png"
    save_figure(out, fig)
    print(f"-> {out}")


def initial_angle_deg(
    positions_m: np.ndarray, heading: tuple[float, float], source_m: np.ndarray
) -> float:
    """The angle between n̂(0) and the source, seen from the swarm's centre [deg, 0-180].

    n̂(0) = R q̂(0), q̂(0) the principal axis of the start's covariance with R q̂(0) · heading
    >= 0 (onboard.core: every agent of a complete graph has this covariance, noise aside).
    """
    centre = positions_m.mean(axis=0)
    offsets = positions_m - centre
    _, vectors = np.linalg.eigh(offsets.T @ offsets)
    q = vectors[:, -1]
    n = np.array([-q[1], q[0]])
    if n @ np.asarray(heading) < 0.0:
        n = -n
    to_source = source_m - centre
    cosine = n @ to_source / np.linalg.norm(to_source)
    return math.degrees(math.acos(max(-1.0, min(1.0, float(cosine)))))


def starts(directory: Path) -> None:
    """Each random start's success over the study's noise levels against its initial angle to
    the source; the spec is configs/studies/<directory's name>.yaml."""
    from onboard.config import apply_overrides, validate_document
    from sim_hil.lockstep import LockstepSimulation
    from sim_hil.scenario import Scenario
    from sim_hil.sweep.runner import plan_sweep

    plan = plan_sweep(Path("configs/studies") / f"{directory.name}.yaml")
    runs = {run.run_id: run for run in plan.runs}
    angles: dict[int, float] = {}
    outcomes: dict[int, list[bool]] = defaultdict(list)
    for row in read_rows(directory):
        if start_label(row["swarm"]) != "random start":
            continue
        seed = int(row["seed"])  # the seed draws the start
        if seed not in angles:
            overrides = runs[row["run_id"]].overrides(plan.spec.fixed)
            scenario = validate_document(
                Scenario, apply_overrides(plan.document, overrides), row["run_id"]
            )
            sim = LockstepSimulation(scenario)
            angles[seed] = initial_angle_deg(
                sim.vehicles.positions_m, scenario.swarm.initial_heading, sim.field.source_m
            )
        outcomes[seed].append(row["success"] == "True")
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    order = sorted(angles, key=angles.__getitem__)
    values = [rate_with_interval(sum(outcomes[s]), len(outcomes[s])) for s in order]
    ax.errorbar(
        [angles[s] for s in order],
        [v[0] for v in values],
        yerr=[[v[1] for v in values], [v[2] for v in values]],
        fmt="o",
        capsize=4,
    )
    for seed in order:
        print(
            f"seed {seed}: angle {angles[seed]:.0f} deg, {sum(outcomes[seed])}/"
            f"{len(outcomes[seed])} noise points met the criteria"
        )
    ax.set_xlim(0, 180)
    ax.set_xticks(range(0, 181, 30))
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("angle between n̂(0) and the source, from the swarm centre [deg]")
    ax.set_ylabel("success rate over the noise levels (95 % Wilson CI)")
    ax.set_title(
        f"{directory.name}: each of the {len(order)} random starts (one dot each, "
        f"{len(outcomes[order[0]])} noise levels)",
        fontsize="medium",
    )
    ax.grid(alpha=0.3)
    out = directory / "start_angle.png"
    save_figure(out, fig)
    print(f"-> {out}")


# ---------------------------------------------------------------- baselines
def baselines(directory: Path) -> None:
    rows = read_rows(directory)
    strategy_key, count_key = "controller.strategy", "swarm.random.count"
    strategies = list(dict.fromkeys(r[strategy_key] for r in rows))
    noises = sorted({float(r[LIGHT]) for r in rows})
    counts = sorted({int(r[count_key]) for r in rows})
    cells = group(rows, lambda r: (r[strategy_key], int(r[count_key]), float(r[LIGHT])))
    fig, axes = plt.subplots(
        2,
        len(counts),
        squeeze=False,
        sharey="row",
        layout="constrained",
        figsize=(4.0 * len(counts), 6.4),
    )
    step = 0.004  # strategies side by side at each noise level
    for j, count in enumerate(counts):
        rate_ax: Axes = axes[0][j]
        time_ax: Axes = axes[1][j]
        for k, strategy in enumerate(strategies):
            x = [100 * (n + (k - (len(strategies) - 1) / 2) * step) for n in noises]
            rates = [rate_with_interval(*successes(cells[(strategy, count, n)])) for n in noises]
            rate_ax.errorbar(
                x,
                [r[0] for r in rates],
                yerr=[[r[1] for r in rates], [r[2] for r in rates]],
                fmt="o-",
                capsize=3,
                label=strategy,
            )
            times = [quartiles(times_to_goal_s(cells[(strategy, count, n)])) for n in noises]
            time_ax.errorbar(
                x,
                [t[0] for t in times],
                yerr=[[t[1] for t in times], [t[2] for t in times]],
                fmt="o-",
                capsize=3,
                label=strategy,
            )
            for n in noises:
                ok, runs = successes(cells[(strategy, count, n)])
                ttg = times_to_goal_s(cells[(strategy, count, n)])
                median = f"{statistics.median(ttg):.2f} s" if ttg else "-"
                print(
                    f"{count} agents, noise {n:.0%}, {strategy}: {ok}/{runs}, "
                    f"median time to goal {median} ({len(ttg)} reached)"
                )
        rate_ax.set_ylim(-0.03, 1.03)
        rate_ax.set_title(f"{count} agents")
        rate_ax.set_xlabel("reading noise (relative) [%]")
        rate_ax.set_ylabel("success rate (95 % Wilson CI)")
        time_ax.set_yscale("log")
        time_ax.set_xlabel("reading noise (relative) [%]")
        time_ax.set_ylabel("time to goal [s] (median, quartiles)")
        for ax in (rate_ax, time_ax):
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize="small", loc="lower left")
    fig.suptitle(
        f"{directory.name}: strategy against the baselines "
        f"({successes(next(iter(cells.values())))[1]} seeds per point)"
    )
    out = directory / "baselines.png"
    save_figure(out, fig)
    print(f"-> {out}")


# ---------------------------------------------------------------- sensitivity
def sensitivity(directory: Path) -> None:
    rows = read_rows(directory)
    dt_key, eps_key = "run.dt_s", "controller.perception.epsilon"
    dts = sorted({float(r[dt_key]) for r in rows})
    epsilons = sorted({float(r[eps_key]) for r in rows})
    cells = group(rows, lambda r: (float(r[dt_key]), float(r[eps_key])))
    fig, (time_ax, rate_ax) = plt.subplots(1, 2, figsize=(11, 4.5), layout="constrained")
    for k, dt in enumerate(dts):
        x = [e * (1 + 0.06 * (k - (len(dts) - 1) / 2)) for e in epsilons]  # side by side
        times = [quartiles(times_to_goal_s(cells[(dt, e)])) for e in epsilons]
        time_ax.errorbar(
            x,
            [t[0] for t in times],
            yerr=[[t[1] for t in times], [t[2] for t in times]],
            fmt="o-",
            capsize=3,
            label=f"dt = {dt:g} s",
        )
        rates = [rate_with_interval(*successes(cells[(dt, e)])) for e in epsilons]
        rate_ax.errorbar(
            x,
            [r[0] for r in rates],
            yerr=[[r[1] for r in rates], [r[2] for r in rates]],
            fmt="o-",
            capsize=3,
            label=f"dt = {dt:g} s",
        )
        for e in epsilons:
            ok, runs = successes(cells[(dt, e)])
            median, below, above = quartiles(times_to_goal_s(cells[(dt, e)]))
            print(
                f"dt {dt:g} s, epsilon {e:g} (tau = dt/epsilon {dt / e:g}): {ok}/{runs}, "
                f"median time to goal {median:.2f} s [q1 {median - below:.2f}, "
                f"q3 {median + above:.2f}]"
            )
    time_ax.set_ylabel("time to goal [s] (median, quartiles)")
    rate_ax.set_ylabel("success rate (95 % Wilson CI)")
    rate_ax.set_ylim(-0.03, 1.03)
    for ax in (time_ax, rate_ax):
        ax.set_xscale("log")
        ax.set_xlabel("epsilon (controller.perception.epsilon)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(f"{directory.name}: time to goal and success against dt and epsilon")
    out = directory / "sensitivity.png"
    save_figure(out, fig)
    print(f"-> {out}")


# ---------------------------------------------------------------- paper figures
def paper(root: Path) -> None:
    panels = [
        (name, read_rows(root / f"paper_{name}"))
        for name in PAPER_ORDER
        if (root / f"paper_{name}" / RESULTS).exists()
    ]
    fig, (rate_ax, time_ax, mae_ax) = plt.subplots(
        1, 3, figsize=(15, 4.8), layout="constrained", width_ratios=[10, 6, 4]
    )
    rates = [rate_with_interval(*successes(rows)) for _, rows in panels]
    rate_ax.errorbar(
        range(len(panels)),
        [r[0] for r in rates],
        yerr=[[r[1] for r in rates], [r[2] for r in rates]],
        fmt="o",
        capsize=4,
    )
    rate_ax.set_xticks(range(len(panels)), [name for name, _ in panels], rotation=30, ha="right")
    rate_ax.set_ylim(-0.03, 1.03)
    rate_ax.set_xlabel("paper panel (scenario)")
    rate_ax.set_ylabel("success rate (95 % Wilson CI)")
    seeking = [(n, r) for n, r in panels if not n.startswith("lct")]
    tracking = [(n, r) for n, r in panels if n.startswith("lct")]
    _dots(time_ax, [(n, times_to_goal_s(r)) for n, r in seeking])
    time_ax.set_ylabel("time to goal [s] (runs that reached it)")
    _dots(
        mae_ax,
        [
            (n, [float(row["level_curve_mae"]) for row in r if row["level_curve_mae"]])
            for n, r in tracking
        ],
    )
    mae_ax.set_yscale("log")  # from 0.01 on the curve to 30 for an agent thrown off it
    mae_ax.set_ylabel("level-curve error |z - z_d| (mean, 2nd half)")
    limits = {_criterion(n, "max_level_curve_mae") for n, _ in tracking} - {None}
    for limit in limits:
        mae_ax.axhline(limit, color="tab:red", ls="--", label=f"criterion {limit:g}")
    if limits:
        mae_ax.legend(fontsize="small")
    for ax in (rate_ax, time_ax, mae_ax):
        ax.grid(alpha=0.3)
    runs = {len(rows) for _, rows in panels}
    fig.suptitle(
        "The paper's simulations from random headings and, but for sim2_left and "
        f"lct7_*, random positions ({'/'.join(map(str, sorted(runs)))} seeds per panel)"
    )
    for name, rows in panels:
        ok, count = successes(rows)
        low, high = wilson_interval(ok, count)
        ttg = times_to_goal_s(rows)
        mae = [float(row["level_curve_mae"]) for row in rows if row["level_curve_mae"]]
        extra = (
            f"time to goal median {statistics.median(ttg):.2f} s "
            f"[{min(ttg):.2f}, {max(ttg):.2f}] ({len(ttg)} reached)"
            if ttg
            else f"level-curve error median {statistics.median(mae):.3f} "
            f"[{min(mae):.3f}, {max(mae):.3f}]"
            if mae
            else ""
        )
        print(f"{name}: {ok}/{count} [{low:.2f}, {high:.2f}]; {extra}")
    out_dir = root / "paper_figures"
    out_dir.mkdir(exist_ok=True)
    out = out_dir / "paper_figures.png"
    save_figure(out, fig)
    print(f"-> {out}")


def _dots(ax: Axes, series: list[tuple[str, list[float]]]) -> None:
    """A box per panel with every run as a dot over it."""
    present = [(i, values) for i, (_, values) in enumerate(series) if values]
    if present:
        ax.boxplot([v for _, v in present], positions=[i for i, _ in present], widths=0.5)
    for i, values in present:
        spread = [i + 0.08 * ((k % 5) - 2) for k in range(len(values))]
        ax.plot(spread, values, ".", alpha=0.5, color="tab:blue")
    ax.set_xticks(range(len(series)), [name for name, _ in series], rotation=30, ha="right")
    ax.set_xlabel("paper panel (scenario)")


def _criterion(scenario: str, key: str) -> float | None:
    path = Path("configs/scenarios") / f"{scenario}.yaml"
    if not path.exists():
        return None
    value = yaml.safe_load(path.read_text()).get("criteria", {}).get(key)
    return None if value is None else float(value)


STUDIES: dict[str, Callable[[Path], None]] = {
    "robustness": robustness,
    "starts": starts,
    "baselines": baselines,
    "sensitivity": sensitivity,
    "paper": paper,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", choices=sorted(STUDIES))
    parser.add_argument(
        "directory", type=Path, help="the sweep's --out (paper: the folder holding every paper_*)"
    )
    args = parser.parse_args()
    STUDIES[args.study](args.directory)


if __name__ == "__main__":
    main()
