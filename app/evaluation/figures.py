"""Figures of closed-loop runs (matplotlib, headless): one run's four panels, boxplots across controllers.

Imported only by the commands that draw, so the rest of ``app`` never pays for matplotlib. Every
function writes a PNG and returns its path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from app.evaluation.metrics import RunSeries

_LEADER = "#1f77b4"
_CHAIR = "#d62728"


def run_figure(series: RunSeries, path: Path, *, title: str, target_distance_m: float = math.nan) -> Path:
    """Trajectory (leader and chair), distance over time, angular offset and linear speed over time."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), constrained_layout=True)
    traj, dist, angle, speed = axes.ravel()
    if np.isfinite(series.chair_xy).any():
        traj.plot(*series.leader_xy.T, color=_LEADER, lw=1.5, label="leader")
        traj.plot(*series.chair_xy.T, color=_CHAIR, lw=1.5, label="chair")
        traj.plot(*series.chair_xy[0], "o", color=_CHAIR, ms=5)
        traj.plot(*series.leader_xy[0], "o", color=_LEADER, ms=5)
        traj.set_aspect("equal", adjustable="datalim")
        traj.legend(loc="best")
    else:
        traj.text(0.5, 0.5, "no ground truth:\nno trajectory", ha="center", va="center")
    traj.set(title="trajectory", xlabel="x (m)", ylabel="y (m)")
    traj.grid(True, alpha=0.3)

    dist.plot(series.t, series.distance_m, color="k", lw=1.0, label="distance")
    if math.isfinite(target_distance_m):
        dist.axhline(target_distance_m, color="g", ls="--", lw=1.0, label=f"target {target_distance_m:.2f} m")
    dist.axhline(0.5, color="r", ls=":", lw=1.0, label="0.5 m")
    dist.set(title=f"distance to leader ({_source(series.geometry_source)})", xlabel="t (s)", ylabel="m")
    dist.legend(loc="best")
    dist.grid(True, alpha=0.3)

    angle.plot(series.t, series.angle_offset_deg, color="k", lw=1.0)
    angle.axhline(0.0, color="g", ls="--", lw=1.0)
    angle.set(title="angular offset (leader bearing from heading)", xlabel="t (s)", ylabel="deg")
    angle.grid(True, alpha=0.3)

    speed.plot(series.t, series.speed_mps, color="k", lw=1.0)
    speed.set(title=f"linear speed ({_source(series.motion_source)})", xlabel="t (s)", ylabel="m/s")
    speed.grid(True, alpha=0.3)

    fig.suptitle(title)
    return save_figure(fig, path)


def boxplots(
    groups: Mapping[str, Mapping[str, Sequence[RunSeries]]],
    path: Path,
    *,
    quantity: str,
    title: str,
) -> Path:
    """One panel per experiment, one box per controller, of a per-tick ``quantity`` pooled over seeds.

    ``groups`` maps experiment -> controller -> runs; ``quantity`` is ``"angle"`` (absolute angular
    offset, degrees) or ``"speed"`` (linear speed, m/s). Whiskers at 1.5 IQR, outliers not drawn (tens of
    thousands of ticks would hide the boxes).
    """
    experiments = list(groups)
    fig, axes = plt.subplots(1, len(experiments), figsize=(4.2 * len(experiments), 4.4), squeeze=False)
    for ax, experiment in zip(axes[0], experiments, strict=True):
        controllers = list(groups[experiment])
        data = [_pooled(groups[experiment][c], quantity) for c in controllers]
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(controllers) + 1), controllers, rotation=30, ha="right")
        ax.set_title(experiment)
        ax.set_ylabel("|angular offset| (deg)" if quantity == "angle" else "linear speed (m/s)")
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def _pooled(runs: Sequence[RunSeries], quantity: str) -> Any:
    if quantity == "angle":
        values = np.concatenate([np.abs(r.angle_offset_deg) for r in runs])
    elif quantity == "speed":
        values = np.concatenate([r.speed_mps for r in runs])
    else:
        raise ValueError(f"unknown quantity {quantity!r}; expected angle or speed")
    return values[np.isfinite(values)]


def _source(source: str) -> str:
    return {"ground_truth": "ground truth", "uwb": "from UWB", "applied": "applied command"}.get(
        source, source
    )


def save_figure(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["boxplots", "plt", "run_figure", "save_figure"]
