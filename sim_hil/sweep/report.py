"""A sweep's report: DIR/report.md, its table per grid point, and the figures it shows.

Success rates carry the Wilson score interval (Wilson 1927), which stays inside [0, 1] and
keeps its coverage for the few seeds a sweep often has, where the normal approximation
p̂ ± z·sqrt(p̂(1 − p̂)/n) collapses to a zero-width interval at 0 or n successes:

    centre = (p̂ + z²/(2n)) / (1 + z²/n)
    half   = z / (1 + z²/n) · sqrt(p̂(1 − p̂)/n + z²/(4n²))        z = 1.96 for 95 %

Figures (PNG, Agg backend): success_rate.png (per grid point, with the intervals),
time_to_goal.png (the distribution per grid point, of the runs that reached the goal), and
for each random key random_<key>.png (success rate in bins of the drawn value).
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: never needs a display
import matplotlib.pyplot as plt
from matplotlib.axes import Axes

from sim_hil.plot import save_figure
from sim_hil.sweep.spec import SweepSpec

Z_95 = 1.959963984540054  # the standard normal's 97.5 % quantile
REPORT_FILE = "report.md"
RANDOM_BINS = 5


def wilson_interval(successes: int, runs: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a success rate, (low, high); (0, 1) for no runs."""
    if not 0 <= successes <= runs:
        raise ValueError(f"{successes} successes of {runs} runs")
    if runs == 0:
        return 0.0, 1.0
    p = successes / runs
    z2n = z * z / runs
    centre = (p + z2n / 2) / (1 + z2n)
    half = z / (1 + z2n) * math.sqrt(p * (1 - p) / runs + z2n / (4 * runs))
    # The bounds hold p̂ itself: at 0 or n successes one equals it up to rounding (1e-17 off),
    # and an error bar of -1e-17 makes matplotlib refuse the report's figure.
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


@dataclass(frozen=True)
class PointSummary:
    """The runs of one grid point, over its seeds and samples."""

    point: int
    label: str  # "key=value, ..." or "all runs"
    values: tuple[str, ...]  # the grid values as results.csv writes them
    runs: int
    successes: int
    errors: int
    times_to_goal_s: tuple[float, ...]

    @property
    def rate(self) -> float:
        return self.successes / self.runs if self.runs else math.nan

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.runs)


def summarise(spec: SweepSpec, rows: list[dict[str, str]]) -> list[PointSummary]:
    """One summary per grid point, in point order. Runs that could not run (an error) count
    as runs, and not as successes."""
    by_point: dict[int, list[dict[str, str]]] = {}
    for row in rows:
        by_point.setdefault(int(row["point"]), []).append(row)
    summaries = []
    for point, members in sorted(by_point.items()):
        values = tuple(members[0][key] for key in spec.grid)
        label = ", ".join(f"{k}={v}" for k, v in zip(spec.grid, values, strict=True))
        summaries.append(
            PointSummary(
                point,
                label or "all runs",
                values,
                len(members),
                sum(row["success"] == "True" for row in members),
                sum(bool(row["error"]) for row in members),
                tuple(float(row["time_to_goal_s"]) for row in members if row["time_to_goal_s"]),
            )
        )
    return summaries


def write_report(
    spec: SweepSpec, rows: list[dict[str, str]], out: Path, *, title: str, planned_runs: int
) -> Path:
    """DIR/report.md and its figures; returns the report's path."""
    summaries = summarise(spec, rows)
    figures = [
        success_rate_figure(spec, summaries, out / "success_rate.png"),
        time_to_goal_figure(summaries, out / "time_to_goal.png"),
    ]
    figures += [random_key_figure(key, rows, out / f"random_{key}.png") for key in spec.random]
    succeeded = sum(s.successes for s in summaries)
    errors = sum(s.errors for s in summaries)
    lines = [
        f"# Sweep: {title}",
        "",
        f"- base scenario: `{spec.scenario}`",
        f"- seeds: {', '.join(map(str, spec.seed_list))}",
        *(f"- grid `{key}`: {', '.join(map(str, values))}" for key, values in spec.grid.items()),
        *(
            f"- random `{key}`: uniform in [{r.low}, {r.high}], {spec.samples} draws "
            f"(sampling_seed {spec.sampling_seed})"
            for key, r in spec.random.items()
        ),
        *(f"- set `{key}`: {value}" for key, value in spec.fixed.items()),
        f"- runs: {len(rows)} of {planned_runs} finished; {succeeded} met the criteria; "
        f"{errors} could not run",
        "",
        "Success rate with its 95 % Wilson score interval; time to goal over the runs that "
        "reached the goal. Every run's metrics are in `results.csv`.",
        "",
        "| point | grid values | runs | success | rate | 95 % CI | median time to goal [s] "
        "| reached goal | errors |",
        "|---:|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    for s in summaries:
        low, high = s.interval
        ttg = f"{statistics.median(s.times_to_goal_s):.2f}" if s.times_to_goal_s else "n/a"
        lines.append(
            f"| {s.point} | {s.label} | {s.runs} | {s.successes} | {s.rate:.2f} "
            f"| [{low:.2f}, {high:.2f}] | {ttg} | {len(s.times_to_goal_s)} "
            f"| {s.errors} |"
        )
    lines += ["", *(f"![{path.stem}]({path.name})" for path in figures), ""]
    report = out / REPORT_FILE
    report.write_text("\n".join(lines))
    return report


def _numeric(values: list[str]) -> list[float] | None:
    try:
        return [float(v) for v in values]
    except ValueError:
        return None


MAX_LABELLED_POINTS = 12  # beyond this, or with long labels, ticks give the point number
MAX_LABEL_CHARS = 40


def _label_points(ax: Axes, summaries: list[PointSummary], xlabel: str) -> None:
    if len(summaries) > MAX_LABELLED_POINTS or any(
        len(s.label) > MAX_LABEL_CHARS for s in summaries
    ):
        # Values that would not fit under the axis: the report's table names each point.
        every = math.ceil(len(summaries) / 24)  # at most 24 numbers under the axis
        ax.set_xticks(
            range(0, len(summaries), every),
            [str(s.point) for s in summaries[::every]],
            fontsize="small",
        )
        ax.set_xlabel(f"{xlabel} (its values: the table of report.md)")
        return
    ax.set_xticks(
        range(len(summaries)),
        [s.label for s in summaries],
        rotation=30 if len(summaries) > 3 else 0,
        ha="right" if len(summaries) > 3 else "center",
        fontsize="small",
    )
    ax.set_xlabel(xlabel)


def success_rate_figure(spec: SweepSpec, summaries: list[PointSummary], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    rates = [s.rate for s in summaries]
    lows = [s.rate - s.interval[0] for s in summaries]
    highs = [s.interval[1] - s.rate for s in summaries]
    x = _numeric([s.values[0] for s in summaries]) if len(spec.grid) == 1 else None
    if x is not None:
        ax.errorbar(x, rates, yerr=[lows, highs], fmt="o-", capsize=4)
        ax.set_xlabel(next(iter(spec.grid)))
    else:
        ax.errorbar(range(len(summaries)), rates, yerr=[lows, highs], fmt="o", capsize=4)
        _label_points(ax, summaries, "grid point")
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("success rate (95 % Wilson CI)")
    ax.set_title(
        f"Success rate per grid point ({summaries[0].runs if summaries else 0} runs each)"
        if len({s.runs for s in summaries}) == 1
        else "Success rate"
    )
    ax.grid(alpha=0.3)
    save_figure(path, fig)
    return path


def time_to_goal_figure(summaries: list[PointSummary], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    data = [list(s.times_to_goal_s) for s in summaries]
    if any(data):
        positions = [i for i, d in enumerate(data) if d]
        ax.boxplot([data[i] for i in positions], positions=positions, widths=0.5)
        for i in positions:  # every run as a dot: a box of three seeds hides nothing then
            spread = [i + 0.15 * ((k % 5) - 2) / 2 for k in range(len(data[i]))]
            ax.plot(spread, data[i], ".", alpha=0.6, color="tab:blue")
        _label_points(ax, summaries, "grid point")
        ax.set_title("Time to goal (runs that reached the goal)")
    else:
        ax.text(
            0.5,
            0.5,
            "no run reached the goal\n(or a level-curve mission)",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
        ax.set_xlabel("grid point")
        ax.set_title("Time to goal")
    ax.set_ylabel("time to goal [s]")
    ax.grid(alpha=0.3)
    save_figure(path, fig)
    return path


def random_key_figure(key: str, rows: list[dict[str, str]], path: Path) -> Path:
    """Success rate over RANDOM_BINS equal-width bins of the drawn value, all points pooled."""
    values = [(float(row[key]), row["success"] == "True") for row in rows if row[key]]
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    if values:
        low, high = min(v for v, _ in values), max(v for v, _ in values)
        width = (high - low) / RANDOM_BINS or 1.0
        bins: list[list[bool]] = [[] for _ in range(RANDOM_BINS)]
        for value, ok in values:
            bins[min(RANDOM_BINS - 1, int((value - low) / width))].append(ok)
        centres, rates, errors_low, errors_high = [], [], [], []
        for i, members in enumerate(bins):
            if not members:
                continue
            rate = sum(members) / len(members)
            lo, hi = wilson_interval(sum(members), len(members))
            centres.append(low + (i + 0.5) * width)
            rates.append(rate)
            errors_low.append(rate - lo)
            errors_high.append(hi - rate)
        ax.errorbar(centres, rates, yerr=[errors_low, errors_high], fmt="o-", capsize=4)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel(f"{key} (bins of the drawn value)")
    ax.set_ylabel("success rate (95 % Wilson CI)")
    ax.set_title(f"Success rate against {key}")
    ax.grid(alpha=0.3)
    save_figure(path, fig)
    return path
