"""Mission figures a paper can print: the map, and the mission's time series beside it.

The map, in the style of the paper's figures: the field as filled contours with a colour bar
(z, with the level curve z = z^d in green when tracking one), each robot's trajectory in its
own colour and named in the legend, a start disc and an end square for every robot, the n̂
arrows at start and end, the sensing graph's edges at the end, the source as a black
diamond, the fence (the arena polygon, dashed) and the run's closest approach.

Beside it, when the run's times are given: z per robot, the swarm centre's distance to the
source (source seeking) or the mean level-curve error |z − z^d| (level curve tracking), and
the smallest distance between two robots with the separation limit.

One colour convention across this PNG, the rerun view and every other view (sim_hil.colours):
n̂ red, q̂ blue, z on viridis. Used by ``swarm sim``, ``swarm sitl`` and ``swarm replay``
(``save_figure``).
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: never needs a display
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from onboard.arena import Arena
from sim_hil.colours import FIELD_COLORMAP, N_HAT, ROBOT_COLORMAP, SOURCE

FloatArray = NDArray[np.float64]
TITLE_WIDTH = 70  # characters per title line: wrapped, never cut


def save_figure(path: Path, fig: Figure) -> None:
    """Write a figure (``trajectory_figure``'s) as a PNG and free it."""
    fig.savefig(path)
    plt.close(fig)


def trajectory_figure(
    positions_m: FloatArray,
    *,
    n_hat: FloatArray | None,
    source_m: FloatArray | None,
    field_z: Callable[[FloatArray], FloatArray] | None = None,
    edges: list[tuple[int, int]] | None = None,
    title: str = "",
    z_desired: float | None = None,
    fence: Arena | None = None,
    closest_approach: tuple[FloatArray, FloatArray] | None = None,
    robot_ids: Sequence[str] | None = None,
    times_s: FloatArray | None = None,
    z: FloatArray | None = None,
    min_separation_m: float | None = None,
    altitude_bands_m: FloatArray | None = None,
) -> Figure:
    """The figure. positions (T, N, 2), n_hat (T, N, 2) or None; field_z maps (M, 2) → (M,);
    z (T, N) the field at the robots (for the time series; from field_z if not given).

    fence: the arena polygon, drawn (and kept in view); closest_approach: the two positions
    of the closest pair over the run, marked with their distance; min_separation_m: the
    separation limit drawn on the separation panel; altitude_bands_m (N, 2): the closest
    pair is of robots whose bands overlap (None: every pair), as in the metrics.
    """
    count = positions_m.shape[1]
    ids = list(robot_ids) if robot_ids is not None else [f"robot {i}" for i in range(count)]
    series = times_s is not None and len(times_s) >= 2
    if series:
        fig = plt.figure(figsize=(12.0, 6.4), dpi=110)
        grid = fig.add_gridspec(3, 2, width_ratios=(1.25, 1.0))
        ax = fig.add_subplot(grid[:, 0])
        panels = [fig.add_subplot(grid[k, 1]) for k in range(3)]
    else:
        fig, ax = plt.subplots(figsize=(7.0, 6.4), dpi=110)
        panels = []
    colours = robot_colours(count)
    lo, hi = _view(positions_m, source_m, fence)
    if field_z is not None:
        _draw_field(fig, ax, field_z, lo=lo, hi=hi, z_desired=z_desired)
    for i in range(count):
        ax.plot(
            positions_m[:, i, 0],
            positions_m[:, i, 1],
            color=colours[i],
            lw=1.2,
            zorder=2,
            label=ids[i],
        )
    if edges:
        end = positions_m[-1]
        for i, j in edges:
            ax.plot(*zip(end[i], end[j], strict=True), color="0.35", lw=0.6, alpha=0.6, zorder=2)
    _draw_robots(ax, positions_m, n_hat, colours, float((hi - lo).max()))
    _draw_safety(ax, fence, closest_approach)
    if source_m is not None:
        ax.scatter(
            [source_m[0]], [source_m[1]], marker="D", s=60, color=SOURCE, zorder=6, label="source"
        )
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (north) [m]")
    ax.set_ylabel("y (east) [m]")
    _legend(ax)
    if series:
        assert times_s is not None
        values = (
            z
            if z is not None
            else (_field_at(field_z, positions_m) if field_z is not None else None)
        )
        _draw_series(
            panels,
            times_s,
            positions_m,
            z=values,
            source_m=source_m,
            z_desired=z_desired,
            min_separation_m=min_separation_m,
            ids=ids,
            colours=colours,
            altitude_bands_m=altitude_bands_m,
        )
    if title:
        fig.suptitle(textwrap.fill(title, TITLE_WIDTH), fontsize=10)
    fig.tight_layout()
    return fig


def robot_colours(count: int) -> list[tuple[float, float, float, float]]:
    """One distinct colour per robot (tab10, then tab20 for larger swarms, cycled)."""
    cmap = plt.get_cmap(ROBOT_COLORMAP if count <= 10 else "tab20")
    size = 10 if count <= 10 else 20
    return [cmap(i % size) for i in range(count)]


def _view(
    positions_m: FloatArray, source_m: FloatArray | None, fence: Arena | None
) -> tuple[FloatArray, FloatArray]:
    xy = positions_m.reshape(-1, 2)
    points = [xy[np.isfinite(xy).all(axis=1)]]
    if source_m is not None:
        points.append(np.asarray(source_m, dtype=np.float64)[None, :])
    if fence is not None:
        points.append(np.asarray(fence.vertices, dtype=np.float64))
    everything = np.vstack(points)
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    pad = 0.12 * max(float((hi - lo).max()), 0.5)
    return lo - pad, hi + pad


def _draw_field(
    fig: Figure,
    ax: Axes,
    field_z: Callable[[FloatArray], FloatArray],
    *,
    lo: FloatArray,
    hi: FloatArray,
    z_desired: float | None,
) -> None:
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 160), np.linspace(lo[1], hi[1], 160))
    gz = np.asarray(field_z(np.column_stack((gx.ravel(), gy.ravel())))).reshape(gx.shape)
    levels = np.unique(np.quantile(gz, np.linspace(0.0, 1.0, 15)))
    filled = ax.contourf(gx, gy, gz, levels=levels, cmap=FIELD_COLORMAP, alpha=0.45, zorder=0)
    ax.contour(gx, gy, gz, levels=levels, colors="0.55", linewidths=0.4, zorder=0)
    bar = fig.colorbar(filled, ax=ax, shrink=0.8, pad=0.02)
    bar.set_label("field z")
    if z_desired is not None:
        ax.contour(gx, gy, gz, levels=[z_desired], colors="tab:green", linewidths=1.8, zorder=1)
        ax.plot([], [], color="tab:green", lw=1.8, label=f"level curve z = {z_desired:g}")


def _draw_robots(
    ax: Axes,
    positions_m: FloatArray,
    n_hat: FloatArray | None,
    colours: list[tuple[float, float, float, float]],
    extent_m: float,
) -> None:
    """Start discs and end squares for every robot, n̂ arrows (red) at both."""
    for k, marker in ((0, "o"), (-1, "s")):
        p = positions_m[k]
        for i in range(p.shape[0]):
            ax.plot(
                p[i, 0],
                p[i, 1],
                marker=marker,
                ms=7,
                color=colours[i],
                mec="k",
                ls="none",
                zorder=4,
            )
        if n_hat is not None:
            scale = 0.06 * extent_m
            ax.quiver(
                p[:, 0],
                p[:, 1],
                n_hat[k][:, 0],
                n_hat[k][:, 1],
                color=N_HAT,
                alpha=0.5 if k == 0 else 1.0,
                angles="xy",
                scale_units="xy",
                scale=1.0 / scale,
                width=0.005,
                zorder=5,
            )
    ax.plot([], [], marker="o", ms=7, color="w", mec="k", ls="none", label="start")
    ax.plot([], [], marker="s", ms=7, color="w", mec="k", ls="none", label="end")
    if n_hat is not None:
        ax.plot([], [], color=N_HAT, lw=2, label="n̂ (start faint, end)")


def _draw_safety(
    ax: Axes, fence: Arena | None, closest_approach: tuple[FloatArray, FloatArray] | None
) -> None:
    """The fence as a dashed polygon, the closest approach as a marked segment."""
    if fence is not None:
        ring = np.asarray((*fence.vertices, fence.vertices[0]), dtype=np.float64)
        ax.plot(ring[:, 0], ring[:, 1], color="k", lw=1.4, ls="--", zorder=3, label="fence")
    if closest_approach is not None:
        a, b = closest_approach
        gap = float(np.hypot(*(np.asarray(a) - np.asarray(b))))
        ax.plot(
            *zip(a, b, strict=True),
            color="tab:orange",
            lw=2.0,
            marker="x",
            ms=7,
            zorder=6,
            label=f"closest approach {gap:.2f} m",
        )


def _legend(ax: Axes) -> None:
    handles, labels = ax.get_legend_handles_labels()
    columns = 1 if len(labels) <= 12 else 2
    ax.legend(handles, labels, loc="best", fontsize=7, ncol=columns, framealpha=0.85)


def _field_at(field_z: Callable[[FloatArray], FloatArray], positions_m: FloatArray) -> FloatArray:
    steps, count = positions_m.shape[:2]
    return np.asarray(field_z(positions_m.reshape(-1, 2))).reshape(steps, count)


def _draw_series(
    panels: list[Axes],
    times_s: FloatArray,
    positions_m: FloatArray,
    *,
    z: FloatArray | None,
    source_m: FloatArray | None,
    z_desired: float | None,
    min_separation_m: float | None,
    ids: list[str],
    colours: list[tuple[float, float, float, float]],
    altitude_bands_m: FloatArray | None,
) -> None:
    """z per robot; centre distance or level-curve error; the closest pair's distance."""
    z_ax, goal_ax, sep_ax = panels
    if z is not None:
        for i in range(z.shape[1]):
            z_ax.plot(times_s, z[:, i], color=colours[i], lw=0.9, label=ids[i])
        if np.nanmin(z) > 0:
            z_ax.set_yscale("log")
        if z_desired is not None:
            z_ax.axhline(z_desired, color="tab:green", lw=1.2, ls="--")
    z_ax.set_ylabel("z at robot")
    if z_desired is not None and z is not None:
        goal_ax.plot(times_s, np.nanmean(np.abs(z - z_desired), axis=1), color="k", lw=1.0)
        goal_ax.set_ylabel("mean |z − z^d|")
    elif source_m is not None:
        centre = np.nanmean(positions_m, axis=1)
        goal_ax.plot(times_s, np.hypot(*(centre - np.asarray(source_m)).T), color="k", lw=1.0)
        goal_ax.set_ylabel("centre to source [m]")
    sep_ax.plot(
        times_s,
        closest_pair_distance(positions_m, altitude_bands_m),
        color="tab:orange",
        lw=1.0,
        label="closest pair",
    )
    if min_separation_m is not None:
        sep_ax.axhline(
            min_separation_m,
            color="tab:red",
            lw=1.2,
            ls="--",
            label=f"limit {min_separation_m:g} m",
        )
        sep_ax.legend(fontsize=7, loc="upper right")
    sep_ax.set_ylabel("closest pair [m]")
    sep_ax.set_xlabel("t [s]")
    for axis in panels:
        axis.grid(True, lw=0.3)
        axis.tick_params(labelsize=8)


def closest_pair_distance(
    positions_m: FloatArray, altitude_bands_m: FloatArray | None = None
) -> FloatArray:
    """(T,) the smallest distance between two robots at each state, of the pairs whose
    altitude bands overlap (NaN with no such pair)."""
    from sim_hil.metrics import overlapping_pairs

    steps, count = positions_m.shape[:2]
    rows, cols = overlapping_pairs(count, altitude_bands_m)
    if len(rows) == 0:
        return np.full(steps, np.nan)
    gaps = positions_m[:, rows, :] - positions_m[:, cols, :]
    with np.errstate(invalid="ignore"):
        return np.nanmin(np.hypot(gaps[..., 0], gaps[..., 1]), axis=1)
