"""Per-tick quantities a recording implies but does not store: the chair's path without ground truth,
the radios' estimate of the leader, and the shadow comparison of recorded predictions.

Each is computed over whole columns (numpy) so a 30-minute session takes milliseconds, and each
matches its live counterpart tick for tick (tests check): the live scene's odometry
(:class:`app.ui.state.LiveState`), its leader fusion (:func:`app.sim.geometry.estimate_leader`) and
the live shadow tracker (:class:`app.evaluation.shadow.ShadowTracker`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from app.evaluation.metrics import MAX_READING_AGE_S
from app.evaluation.shadow import ShadowMetrics, ShadowTracker
from app.sim.geometry import DEFAULT_MOUNTS, RadioMount, estimate_leader
from recorder.arrays import SessionArrays
from recorder.metadata import radio_mounts
from recorder.model import Command, Mode

F64 = npt.NDArray[np.float64]

MAX_STEP_S = 0.2
"""Dead reckoning counts at most this much motion across a gap in the ticks (as the live scene does)."""


def dead_reckon(applied: F64, t: F64) -> F64:
    """``(N, 3)`` poses from the applied commands (unicycle), from the origin at the first tick.

    Each command drives the interval until the next tick (what the base was told at tick ``i`` moves
    the chair between ``i`` and ``i + 1``); a gap counts at most :data:`MAX_STEP_S`. The live scene's
    odometry (:class:`app.ui.state.LiveState`) integrates the same way, so both draw the same path.
    """
    n = len(t)
    out = np.zeros((n, 3))
    if n < 2:
        return out
    dt = np.clip(np.diff(t), 0.0, MAX_STEP_S)
    v = np.nan_to_num(applied[:-1, 0])
    w = np.nan_to_num(applied[:-1, 1])
    yaw = np.cumsum(w * dt)
    out[1:, 0] = np.cumsum(v * np.cos(yaw) * dt)
    out[1:, 1] = np.cumsum(v * np.sin(yaw) * dt)
    out[1:, 2] = yaw
    return out


def session_mounts(arrays: SessionArrays) -> tuple[RadioMount, RadioMount]:
    """Where the session says its two radios sat (the defaults for what it does not say)."""
    recorded = radio_mounts(arrays.metadata) or ()
    first, second = (RadioMount(*recorded[k]) if k < len(recorded) else DEFAULT_MOUNTS[k] for k in range(2))
    return first, second


def leader_estimate_chair(arrays: SessionArrays, mounts: tuple[RadioMount, RadioMount]) -> F64:
    """``(N, 2)`` the leader in the chair frame, fused as :func:`app.sim.geometry.estimate_leader` does
    (the live scene's estimate); NaN where the radios say nothing about direction.

    The angle fixes (almost every tick) are computed over whole columns; the rare ticks with two fresh
    ranges and no angle go through ``estimate_leader`` itself for its trilateration.
    """
    with np.errstate(invalid="ignore"):
        fresh = arrays.range_valid & (arrays.uwb_age <= MAX_READING_AGE_S)
    fix = fresh & arrays.aoa_valid
    xs, ys = [], []
    for k, mount in enumerate(mounts):
        ranges = np.maximum(arrays.ranges[:, k], 0.0)
        angle = mount.yaw + arrays.aoas[:, k]
        xs.append(np.where(fix[:, k], mount.x + ranges * np.cos(angle), np.nan))
        ys.append(np.where(fix[:, k], mount.y + ranges * np.sin(angle), np.nan))
    x, y = np.stack(xs), np.stack(ys)
    count = fix.sum(axis=1)
    out = np.full((len(arrays), 2), np.nan)
    with np.errstate(invalid="ignore"):
        out[:, 0] = np.where(count > 0, np.nansum(x, axis=0) / np.maximum(count, 1), np.nan)
        out[:, 1] = np.where(count > 0, np.nansum(y, axis=0) / np.maximum(count, 1), np.nan)
    for row in np.flatnonzero((count == 0) & fresh.all(axis=1)).tolist():
        found = estimate_leader(arrays.tick(row).observation, mounts, max_age_s=MAX_READING_AGE_S)
        if found is not None:
            out[row] = found
    return out


def chair_to_world_array(pose: F64, local: F64) -> F64:
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    x = pose[:, 0] + c * local[:, 0] - s * local[:, 1]
    y = pose[:, 1] + s * local[:, 0] + c * local[:, 1]
    return np.stack([x, y], axis=1)


def recorded_shadow_metrics(arrays: SessionArrays) -> ShadowMetrics | None:
    """The shadow comparison of the predictions recorded in shadow mode (``None`` without any)."""
    shadow = (arrays.mode == Mode.SHADOW) & arrays.controller_valid
    if not shadow.any():
        return None
    tracker = ShadowTracker()
    human, human_valid, age = arrays.human, arrays.human_valid, arrays.human_age
    policy, index, stamp = arrays.controller, arrays.index, arrays.stamp_ns
    previous = -2
    for row in np.flatnonzero(shadow).tolist():
        if row != previous + 1:
            tracker.break_run()
        previous = row
        tracker.compare(
            int(index[row]),
            int(stamp[row]),
            Command(float(human[row, 0]), float(human[row, 1])) if human_valid[row] else None,
            float(age[row]),
            Command(float(policy[row, 0]), float(policy[row, 1])),
        )
    return tracker.metrics()


__all__ = [
    "MAX_STEP_S",
    "chair_to_world_array",
    "dead_reckon",
    "leader_estimate_chair",
    "recorded_shadow_metrics",
]
