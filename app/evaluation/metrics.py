"""Closed-loop metrics of one run: how well the chair followed, and how comfortable the ride was.

One module for every consumer (``followme evaluate``, ``followme table2``, shadow mode and the session
review), so a figure means the same thing wherever it is shown. Everything is computed from a recorded
session (:class:`~recorder.arrays.SessionArrays`) in two steps:

1. :func:`run_series` turns the ticks into per-tick quantities (:class:`RunSeries`): distance to the
   leader, angular offset, linear and angular speed and their derivatives, out-of-view and safety-stop
   flags. Figures and boxplots are drawn from these.
2. :func:`run_metrics` reduces a series to one :class:`RunMetrics`; :func:`aggregate` averages runs.

**Where the geometry comes from.** With ground truth (a simulated session) the distance is from the
chair's origin (the drive axle's centre) to the leader, and the angular offset is the bearing of the
leader from the chair's heading. Without it (a real recording) both come from the radios alone (readings
at most 0.15 s old): the distance is ``(r1 + r2) / 2`` and the bearing that of the point the two
radios' (range, AoA) designate,
so they carry the radios' bias and noise. ``RunMetrics.geometry_source`` says which
(``"ground_truth"`` / ``"uwb"``); a target distance must be measured the same way (a policy's
checkpoint keeps both: ``mean_true_following_distance_m`` and ``mean_following_distance_m``).

**Where the motion comes from.** With ground truth, the chair's true speeds from its pose (forward
displacement and heading change per tick), so the chair's own lag and the safety layer's ramps are part of
what is judged; without, the applied command (what the base was told). Acceleration and jerk are the
first and second differences of those speeds per tick period. Ride comfort is judged by RMS acceleration
and jerk: the spread of the speed is reported too (the paper's boxplots), but it also grows when a chair
matches a leader who changes pace, so it is not the comfort criterion.

A difference across a gap in the ticks (a stamp step beyond 1.5 periods: skipped ticks, a recovered
file) is not a derivative and is left out (NaN).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from recorder.arrays import SessionArrays
from recorder.metadata import radio_mounts, sensor_field_of_view
from recorder.model import TICK_PERIOD_S, TickFlag

F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Source = Literal["ground_truth", "uwb"]
MotionSource = Literal["ground_truth", "applied"]

SAFETY_STOP_FLAGS = (
    TickFlag.ESTOP | TickFlag.WATCHDOG | TickFlag.UWB_STOP | TickFlag.NONFINITE_COMMAND | TickFlag.LEADER_FAR
)
"""Flags under which the safety layer stopped (or is stopping) the chair, whatever was asked."""

DEFAULT_MOUNTS: tuple[tuple[float, float, float], ...] = ((0.35, 0.25, 0.0), (0.35, -0.25, 0.0))
"""Radio mounts assumed when a session does not record them (the simulator's defaults)."""
MAX_READING_AGE_S = 0.15
"""Without ground truth, a radio's reading counts only while this fresh (the safety layer's default)."""
DEFAULT_FOV_RAD = math.radians(65.0)
"""Half field of view assumed when a session does not record its sensor model."""
_GAP_FACTOR = 1.5


@dataclass(frozen=True, eq=False)
class RunSeries:
    """Per-tick quantities of one run (length ``N`` = ticks; NaN where a value is unknown)."""

    t: F64
    distance_m: F64
    angle_offset_deg: F64
    """Bearing of the leader from the chair's heading, positive to the left."""
    speed_mps: F64
    yaw_rate_rps: F64
    accel_mps2: F64
    yaw_accel_rps2: F64
    jerk_mps3: F64
    yaw_jerk_rps3: F64
    out_of_view: BoolArray
    """The leader outside both radios' field of view (from ground truth), or no valid angle on either
    radio (without ground truth)."""
    safety_stop: BoolArray
    intervention: BoolArray
    leader_xy: F64
    """``(N, 2)`` true leader positions (NaN without ground truth): for trajectory figures."""
    chair_xy: F64
    geometry_source: Source
    motion_source: MotionSource
    period_s: float

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class RunMetrics:
    """The figures of one run (or, from :func:`aggregate`, of several). Angles in degrees."""

    ticks: int
    duration_s: float
    angle_mae_deg: float
    angle_max_deg: float
    distance_mean_m: float
    distance_mae_m: float
    """Mean absolute difference between the distance and ``target_distance_m`` (NaN without target)."""
    target_distance_m: float
    min_distance_m: float
    max_distance_m: float
    speed_mean: float
    speed_std: float
    yaw_rate_mean: float
    yaw_rate_std: float
    accel_rms: float
    yaw_accel_rms: float
    jerk_rms: float
    yaw_jerk_rms: float
    out_of_view_s: float
    safety_stop_ticks: int
    interventions: int
    """Takeovers: how many separate stretches of intervention ticks."""
    geometry_source: str
    motion_source: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: non-finite figures become ``None``."""
        return {k: _jsonable(v) for k, v in asdict(self).items()}


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run_series(arrays: SessionArrays) -> RunSeries:
    """The per-tick quantities of a recorded session (see the module docstring for the sources)."""
    n = len(arrays)
    period = _period_s(arrays)
    step = np.diff(arrays.stamp_ns) * 1e-9
    contiguous = (step > 0) & (step <= _GAP_FACTOR * period)
    truth = arrays.truth_valid
    geometry: Source = "ground_truth" if n and truth.all() else "uwb"
    if geometry == "ground_truth":
        distance, bearing = _truth_geometry(arrays)
        out_of_view = _truth_out_of_view(arrays)
    else:
        distance, bearing = _uwb_geometry(arrays)
        fresh = _fresh(arrays)
        out_of_view = np.logical_not((arrays.aoa_valid & fresh).any(axis=1))
    motion: MotionSource = "ground_truth" if geometry == "ground_truth" else "applied"
    if motion == "ground_truth":
        speed, yaw_rate = _truth_speeds(arrays, contiguous, period)
    else:
        speed, yaw_rate = arrays.applied[:, 0].copy(), arrays.applied[:, 1].copy()
    accel = _derivative(speed, contiguous, period)
    yaw_accel = _derivative(yaw_rate, contiguous, period)
    flags = arrays.flags.astype(np.int64)
    return RunSeries(
        t=arrays.t.copy(),
        distance_m=distance,
        angle_offset_deg=np.degrees(bearing),
        speed_mps=speed,
        yaw_rate_rps=yaw_rate,
        accel_mps2=accel,
        yaw_accel_rps2=yaw_accel,
        jerk_mps3=_derivative(accel, contiguous, period),
        yaw_jerk_rps3=_derivative(yaw_accel, contiguous, period),
        out_of_view=out_of_view,
        safety_stop=(flags & int(SAFETY_STOP_FLAGS)) != 0,
        intervention=arrays.intervention.copy(),
        leader_xy=np.where(truth[:, None], arrays.leader_pose[:, :2], np.nan),
        chair_xy=np.where(truth[:, None], arrays.chair_pose[:, :2], np.nan),
        geometry_source=geometry,
        motion_source=motion,
        period_s=period,
    )


def run_metrics(run: SessionArrays | RunSeries, target_distance_m: float = math.nan) -> RunMetrics:
    """Reduce a run to its figures. ``target_distance_m`` must be measured as the run's geometry is."""
    series = run if isinstance(run, RunSeries) else run_series(run)
    offset = np.abs(series.angle_offset_deg)
    distance = series.distance_m
    return RunMetrics(
        ticks=len(series),
        duration_s=float(series.t[-1] - series.t[0] + series.period_s) if len(series) else 0.0,
        angle_mae_deg=_nanmean(offset),
        angle_max_deg=_nanmax(offset),
        distance_mean_m=_nanmean(distance),
        distance_mae_m=_nanmean(np.abs(distance - target_distance_m)),
        target_distance_m=float(target_distance_m),
        min_distance_m=_nanmin(distance),
        max_distance_m=_nanmax(distance),
        speed_mean=_nanmean(series.speed_mps),
        speed_std=_nanstd(series.speed_mps),
        yaw_rate_mean=_nanmean(series.yaw_rate_rps),
        yaw_rate_std=_nanstd(series.yaw_rate_rps),
        accel_rms=_nanrms(series.accel_mps2),
        yaw_accel_rms=_nanrms(series.yaw_accel_rps2),
        jerk_rms=_nanrms(series.jerk_mps3),
        yaw_jerk_rms=_nanrms(series.yaw_jerk_rps3),
        out_of_view_s=float(series.out_of_view.sum()) * series.period_s,
        safety_stop_ticks=int(series.safety_stop.sum()),
        interventions=_stretches(series.intervention),
        geometry_source=series.geometry_source,
        motion_source=series.motion_source,
    )


_MINIMUM_KEYS = ("min_distance_m",)
_MAXIMUM_KEYS = ("max_distance_m", "angle_max_deg")
_SUM_KEYS = ("ticks", "duration_s", "out_of_view_s", "safety_stop_ticks", "interventions")


def aggregate(runs: Sequence[RunMetrics]) -> dict[str, Any]:
    """Several runs as one JSON object: means, except the minimum distance (the closest any run came),
    the maxima, and the counts and durations (summed). ``runs`` must not be empty."""
    if not runs:
        raise ValueError("aggregate() needs at least one run")
    out: dict[str, Any] = {"runs": len(runs)}
    for key, first in asdict(runs[0]).items():
        values = [getattr(r, key) for r in runs]
        if isinstance(first, str):
            out[key] = first if all(v == first for v in values) else "mixed"
        elif key in _MINIMUM_KEYS:
            out[key] = _jsonable(_nanreduce(min, values))
        elif key in _MAXIMUM_KEYS:
            out[key] = _jsonable(_nanreduce(max, values))
        elif key in _SUM_KEYS:
            out[key] = sum(values)
        else:
            finite = [float(v) for v in values if math.isfinite(v)]
            out[key] = statistics.fmean(finite) if finite else None
    return out


# -- geometry --------------------------------------------------------------------------------------------


def _truth_geometry(arrays: SessionArrays) -> tuple[F64, F64]:
    """Distance and bearing (from the heading, positive to the left) of the leader in the chair frame."""
    px, py = _leader_in_chair_frame(arrays)
    return np.hypot(px, py), np.arctan2(py, px)


def _leader_in_chair_frame(arrays: SessionArrays) -> tuple[F64, F64]:
    dx = arrays.leader_pose[:, 0] - arrays.chair_pose[:, 0]
    dy = arrays.leader_pose[:, 1] - arrays.chair_pose[:, 1]
    c, s = np.cos(arrays.chair_pose[:, 2]), np.sin(arrays.chair_pose[:, 2])
    return c * dx + s * dy, -s * dx + c * dy


def _truth_out_of_view(arrays: SessionArrays) -> BoolArray:
    mounts = radio_mounts(arrays.metadata) or DEFAULT_MOUNTS
    fov = sensor_field_of_view(arrays.metadata) or DEFAULT_FOV_RAD
    px, py = _leader_in_chair_frame(arrays)
    seen = np.zeros(len(arrays), dtype=bool)
    for mx, my, yaw in mounts:
        seen |= np.abs(_wrap(np.arctan2(py - my, px - mx) - yaw)) <= fov
    return ~seen


def _uwb_geometry(arrays: SessionArrays) -> tuple[F64, F64]:
    """Distance ``(r1 + r2) / 2`` (one radio's range when only one is valid) and the fused bearing.

    The bearing is that of the mean of the points each radio with a valid range and angle designates,
    as :func:`app.sim.geometry.estimate_leader` fuses them; NaN where neither radio has both.
    """
    fresh = _fresh(arrays)
    distance = _row_mean(np.where(fresh, arrays.ranges, np.nan), axis=1)
    mounts = radio_mounts(arrays.metadata) or DEFAULT_MOUNTS
    xs, ys = [], []
    for k, (mx, my, yaw) in enumerate(mounts[:2]):
        ok = fresh[:, k] & arrays.aoa_valid[:, k]
        angle = yaw + arrays.aoas[:, k]
        xs.append(np.where(ok, mx + arrays.ranges[:, k] * np.cos(angle), np.nan))
        ys.append(np.where(ok, my + arrays.ranges[:, k] * np.sin(angle), np.nan))
    return distance, np.arctan2(_row_mean(np.stack(ys), axis=0), _row_mean(np.stack(xs), axis=0))


def _fresh(arrays: SessionArrays) -> BoolArray:
    """Per tick and radio: a valid range no older than :data:`MAX_READING_AGE_S` (a held, stale reading
    says nothing about now)."""
    with np.errstate(invalid="ignore"):
        return arrays.range_valid & (arrays.uwb_age <= MAX_READING_AGE_S)


def _row_mean(stack: F64, axis: int) -> F64:
    """Mean of the finite entries along ``axis``; NaN where there are none (no warning)."""
    finite = np.isfinite(stack)
    count = finite.sum(axis=axis)
    total = np.where(finite, stack, 0.0).sum(axis=axis)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


# -- motion ----------------------------------------------------------------------------------------------


def _truth_speeds(arrays: SessionArrays, contiguous: BoolArray, period: float) -> tuple[F64, F64]:
    """Forward speed and yaw rate of the chair over each tick, from consecutive true poses."""
    pose = arrays.chair_pose
    n = len(arrays)
    speed = np.full(n, np.nan)
    yaw_rate = np.full(n, np.nan)
    if n < 2:
        return speed, yaw_rate
    dyaw = _wrap(np.diff(pose[:, 2]))
    mid = pose[:-1, 2] + 0.5 * dyaw
    forward = np.diff(pose[:, 0]) * np.cos(mid) + np.diff(pose[:, 1]) * np.sin(mid)
    speed[1:] = np.where(contiguous, forward / period, np.nan)
    yaw_rate[1:] = np.where(contiguous, dyaw / period, np.nan)
    return speed, yaw_rate


def _derivative(values: F64, contiguous: BoolArray, period: float) -> F64:
    out = np.full(values.shape, np.nan)
    if len(values) >= 2:
        out[1:] = np.where(contiguous, np.diff(values) / period, np.nan)
    return out


def _period_s(arrays: SessionArrays) -> float:
    if len(arrays) < 2:
        return TICK_PERIOD_S
    step = float(np.median(np.diff(arrays.stamp_ns))) * 1e-9
    return step if step > 0 else TICK_PERIOD_S


# -- reductions ------------------------------------------------------------------------------------------


def _wrap(angle: F64) -> F64:
    return np.asarray((angle + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


def _finite(values: F64) -> F64:
    return values[np.isfinite(values)]


def _nanmean(values: F64) -> float:
    v = _finite(values)
    return float(v.mean()) if v.size else math.nan


def _nanstd(values: F64) -> float:
    v = _finite(values)
    return float(v.std()) if v.size else math.nan


def _nanrms(values: F64) -> float:
    v = _finite(values)
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


def _nanmin(values: F64) -> float:
    v = _finite(values)
    return float(v.min()) if v.size else math.nan


def _nanmax(values: F64) -> float:
    v = _finite(values)
    return float(v.max()) if v.size else math.nan


def _nanreduce(reduce: Any, values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(reduce(finite)) if finite else math.nan


def _stretches(mask: BoolArray) -> int:
    """How many separate runs of True ``mask`` holds."""
    if not mask.size:
        return 0
    m = mask.astype(np.int8)
    return int(m[0]) + int((np.diff(m) == 1).sum())


__all__ = [
    "SAFETY_STOP_FLAGS",
    "RunMetrics",
    "RunSeries",
    "aggregate",
    "run_metrics",
    "run_series",
]
