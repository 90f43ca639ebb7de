"""Trajectory plots in the style of the paper's figures.

Field contours, pink trajectories, the agents as blue discs at the start and end, their n̂
arrows blue at the start and red at the end, the sensing graph's edges at the end, and the
source as a black diamond. Used by ``swarm sim`` and by replay of recorded runs.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: never needs a display
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from numpy.typing import NDArray

from onboard.arena import Arena

FloatArray = NDArray[np.float64]


def plot_trajectories(
    path: Path,
    positions_m: FloatArray,
    *,
    n_hat: FloatArray | None,
    source_m: FloatArray | None,
    field_z: object | None = None,
    edges: list[tuple[int, int]] | None = None,
    title: str = "",
    z_desired: float | None = None,
    fence: Arena | None = None,
    closest_approach: tuple[FloatArray, FloatArray] | None = None,
) -> None:
    """Write a PNG. positions (T, N, 2), n_hat (T, N, 2) or None; field_z maps (M, 2) → (M,).

    fence: the arena polygon, drawn (and kept in view); closest_approach: the two positions
    of the closest pair of robots over the run, marked with their distance.
    """
    fig, ax = plt.subplots(figsize=(6.4, 6.0), dpi=110)
    xy = positions_m.reshape(-1, 2)
    points = [xy] if source_m is None else [xy, np.asarray(source_m)[None, :]]
    if fence is not None:
        points.append(np.asarray(fence.vertices, dtype=np.float64))
    everything = np.vstack(points)
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    pad = 0.15 * max(float((hi - lo).max()), 0.5)
    lo, hi = lo - pad, hi + pad
    if field_z is not None:
        gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 160), np.linspace(lo[1], hi[1], 160))
        grid = np.column_stack((gx.ravel(), gy.ravel()))
        gz = np.asarray(field_z(grid)).reshape(gx.shape)  # type: ignore[operator]
        levels = np.quantile(gz, np.linspace(0.02, 0.98, 14))
        ax.contour(gx, gy, gz, levels=np.unique(levels), colors="0.65", linewidths=0.7)
        if z_desired is not None:
            ax.contour(gx, gy, gz, levels=[z_desired], colors="tab:green", linewidths=1.6)
    for i in range(positions_m.shape[1]):
        ax.plot(positions_m[:, i, 0], positions_m[:, i, 1], color="hotpink", lw=1.0, zorder=1)
    _draw_safety(ax, fence, closest_approach)
    if edges:
        end = positions_m[-1]
        for i, j in edges:
            ax.plot(*zip(end[i], end[j], strict=True), color="tab:blue", lw=0.6, alpha=0.6)
    scale = 0.06 * float((hi - lo).max())
    for k, colour in ((0, "tab:blue"), (-1, "tab:red")):
        p = positions_m[k]
        ax.scatter(p[:, 0], p[:, 1], s=36, color="tab:blue", edgecolor="k", zorder=3)
        if n_hat is not None:
            ax.quiver(p[:, 0], p[:, 1], n_hat[k][:, 0], n_hat[k][:, 1], color=colour,
                      angles="xy", scale_units="xy", scale=1.0 / scale, width=0.005, zorder=4)
    if source_m is not None:
        ax.scatter([source_m[0]], [source_m[1]], marker="D", s=60, color="k", zorder=5)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _draw_safety(ax: Axes, fence: Arena | None,
                 closest_approach: tuple[FloatArray, FloatArray] | None) -> None:
    """The fence as a dashed polygon, the closest approach as a marked segment, a legend."""
    if fence is not None:
        ring = np.asarray((*fence.vertices, fence.vertices[0]), dtype=np.float64)
        ax.plot(ring[:, 0], ring[:, 1], color="k", lw=1.4, ls="--", zorder=2, label="fence")
    if closest_approach is not None:
        a, b = closest_approach
        gap = float(np.hypot(*(np.asarray(a) - np.asarray(b))))
        ax.plot(*zip(a, b, strict=True), color="tab:orange", lw=2.0, marker="x",
                ms=7, zorder=5, label=f"closest approach {gap:.2f} m")
    if fence is not None or closest_approach is not None:
        ax.legend(loc="best", fontsize=8)
