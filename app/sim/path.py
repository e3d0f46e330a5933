"""The leader's path: a densely sampled trajectory, interpolated in constant time.

A path is stored on a uniform time grid (every ``PATH_SAMPLE_DT_S``) so that ``position(t)`` is an
index and a linear interpolation: no search, no numpy call, cheap enough for every radio sample of a
simulation running hundreds of times faster than real time. Before its start a path holds its first
pose; after its end the leader stands at the last one.

Paths come from the built-in scenarios (:mod:`app.sim.scenarios`) or from a CSV file of ``t,x,y``
(seconds, metres, world frame; see :func:`load_leader_csv`).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from app.sim.geometry import wrap_angle
from recorder.model import Pose2D

PATH_SAMPLE_DT_S = 0.02
"""Grid spacing of a stored path. Linear interpolation between samples 2 cm apart at walking speed
leaves a chord error under 0.1 mm on a 3 m circle."""

_STILL_MPS = 1e-6


class LeaderPath:
    """Where the leader is at any time: position, heading (direction of travel) and speed.

    Build one with :meth:`from_samples` (values on the uniform grid) or :meth:`from_points` (any
    increasing times, resampled onto the grid).
    """

    __slots__ = ("_heading", "_inv_dt", "_last", "_speed", "_x", "_y", "name", "sample_dt")

    def __init__(
        self,
        name: str,
        sample_dt: float,
        x: Sequence[float],
        y: Sequence[float],
        *,
        heading: Sequence[float],
        speed: Sequence[float],
    ) -> None:
        n = len(x)
        if n < 2 or not (len(y) == len(heading) == len(speed) == n):
            raise ValueError(f"a leader path needs at least 2 samples of equal length (got {n})")
        if not sample_dt > 0.0:
            raise ValueError(f"sample_dt must be positive, got {sample_dt}")
        self.name = name
        self.sample_dt = sample_dt
        self._inv_dt = 1.0 / sample_dt
        self._x = array("d", x)
        self._y = array("d", y)
        self._heading = array("d", heading)
        self._speed = array("d", speed)
        self._last = n - 1

    @classmethod
    def from_samples(
        cls,
        name: str,
        x: Sequence[float],
        y: Sequence[float],
        *,
        heading: Sequence[float],
        speed: Sequence[float],
        sample_dt: float = PATH_SAMPLE_DT_S,
    ) -> LeaderPath:
        """A path from values already on the uniform grid (sample ``k`` at ``k * sample_dt``)."""
        return cls(name, sample_dt, x, y, heading=heading, speed=speed)

    @classmethod
    def from_points(
        cls,
        name: str,
        t: Sequence[float],
        x: Sequence[float],
        y: Sequence[float],
        sample_dt: float = PATH_SAMPLE_DT_S,
    ) -> LeaderPath:
        """Resample timed points (``t`` strictly increasing, starting anywhere) onto the grid, from 0.

        Positions are interpolated linearly; speed and heading are those of the segment being walked
        (heading held through stops, and taken from the first movement before it).
        """
        ts = np.asarray(t, dtype=np.float64) - float(t[0])
        xs = np.asarray(x, dtype=np.float64)
        ys = np.asarray(y, dtype=np.float64)
        seg_len = np.hypot(np.diff(xs), np.diff(ys))
        seg_speed = seg_len / np.diff(ts)
        seg_heading = np.arctan2(np.diff(ys), np.diff(xs))
        moving = np.flatnonzero(seg_len > 1e-9)
        held = np.zeros_like(seg_heading)
        if moving.size:
            # Hold the last moving segment's heading through segments that do not move.
            index = np.maximum.accumulate(np.where(seg_len > 1e-9, np.arange(seg_len.size), -1))
            index[index < 0] = moving[0]
            held = seg_heading[index]
        n = math.ceil(ts[-1] / sample_dt - 1e-9) + 1
        grid = np.arange(n, dtype=np.float64) * sample_dt
        seg = np.clip(np.searchsorted(ts, grid, side="right") - 1, 0, seg_len.size - 1)
        speed = np.where(grid < ts[-1], seg_speed[seg], 0.0)
        return cls(
            name,
            sample_dt,
            np.interp(grid, ts, xs).tolist(),
            np.interp(grid, ts, ys).tolist(),
            heading=held[seg].tolist(),
            speed=speed.tolist(),
        )

    @property
    def duration_s(self) -> float:
        """Time of the last sample; the leader stands at the last pose after it."""
        return self._last * self.sample_dt

    @property
    def length_m(self) -> float:
        """Distance walked along the path (the sum of the sampled steps)."""
        xs = np.frombuffer(self._x, dtype=np.float64)
        ys = np.frombuffer(self._y, dtype=np.float64)
        return float(np.hypot(np.diff(xs), np.diff(ys)).sum())

    def position(self, t: float) -> tuple[float, float]:
        """The leader's (x, y) in the world frame at time ``t`` (s)."""
        u = t * self._inv_dt
        if u <= 0.0:
            return self._x[0], self._y[0]
        i = int(u)
        if i >= self._last:
            return self._x[self._last], self._y[self._last]
        f = u - i
        xs = self._x
        ys = self._y
        x0 = xs[i]
        y0 = ys[i]
        return x0 + f * (xs[i + 1] - x0), y0 + f * (ys[i + 1] - y0)

    def heading(self, t: float) -> float:
        """The direction the leader walks (or last walked) at ``t``, in ``(-pi, pi]``."""
        u = t * self._inv_dt
        if u <= 0.0:
            return self._heading[0]
        i = int(u)
        if i >= self._last:
            return self._heading[self._last]
        h0 = self._heading[i]
        return wrap_angle(h0 + (u - i) * wrap_angle(self._heading[i + 1] - h0))

    def speed(self, t: float) -> float:
        """The leader's walking speed (m/s) at ``t``."""
        u = t * self._inv_dt
        if u < 0.0:
            return 0.0
        i = int(u)
        if i >= self._last:
            return self._speed[self._last] if u == self._last else 0.0
        s0 = self._speed[i]
        return s0 + (u - i) * (self._speed[i + 1] - s0)

    def pose(self, t: float) -> Pose2D:
        """Position and heading at ``t`` as a :class:`Pose2D`."""
        x, y = self.position(t)
        return Pose2D(x, y, self.heading(t))

    def arrays(self) -> tuple[NDArray[np.float64], ...]:
        """The grid as numpy arrays ``(t, x, y, heading, speed)``, for plots and analysis."""
        t = np.arange(self._last + 1, dtype=np.float64) * self.sample_dt
        return (
            t,
            np.array(self._x, dtype=np.float64),
            np.array(self._y, dtype=np.float64),
            np.array(self._heading, dtype=np.float64),
            np.array(self._speed, dtype=np.float64),
        )

    def with_duration(self, duration_s: float) -> LeaderPath:
        """This path cut at ``duration_s``, or extended to it with the leader standing at the end."""
        if not duration_s > 0.0:
            raise ValueError(f"duration_s must be positive, got {duration_s}")
        n = max(round(duration_s / self.sample_dt), 1) + 1
        keep = min(n, self._last + 1)
        extra = n - keep
        last = keep - 1
        speed = list(self._speed[:keep])
        if extra:
            speed[-1] = 0.0
        return LeaderPath(
            self.name,
            self.sample_dt,
            list(self._x[:keep]) + [self._x[last]] * extra,
            list(self._y[:keep]) + [self._y[last]] * extra,
            heading=list(self._heading[:keep]) + [self._heading[last]] * extra,
            speed=speed + [0.0] * extra,
        )

    def __repr__(self) -> str:
        return f"LeaderPath({self.name!r}, {self.duration_s:.2f} s, {self.length_m:.2f} m)"


def load_leader_csv(path: str | Path) -> LeaderPath:
    """Read a leader path from a CSV file of ``t,x,y`` rows (seconds, metres, world frame).

    A header line ``t,x,y`` is optional; blank lines and lines starting with ``#`` are skipped. Times must
    be finite and strictly increasing, and there must be at least two rows. The path is shifted in time
    to start at 0 but not in space: the chair starts at the origin facing +x, so a file should start
    ahead of it (for example at ``(2, 0)``). Errors are ``ValueError``\\ s naming the file and the line.
    """
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"leader path file {file} does not exist") from None
    ts: list[float] = []
    xs: list[float] = []
    ys: list[float] = []
    header_allowed = True
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = [f.strip() for f in stripped.split(",")]
        values = _floats(fields)
        if values is None and header_allowed:
            if [f.lower() for f in fields] != ["t", "x", "y"]:
                raise ValueError(f"{file}:{lineno}: expected the header 't,x,y' or numbers, got {stripped!r}")
            header_allowed = False
            continue
        header_allowed = False
        if values is None:
            raise ValueError(f"{file}:{lineno}: not a number in {stripped!r}")
        if len(values) != 3:
            raise ValueError(f"{file}:{lineno}: expected 3 values t,x,y, got {len(values)}")
        t, x, y = values
        if not (math.isfinite(t) and math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"{file}:{lineno}: non-finite value in {stripped!r}")
        if ts and t <= ts[-1]:
            raise ValueError(f"{file}:{lineno}: time {t:g} s does not increase (previous row {ts[-1]:g} s)")
        ts.append(t)
        xs.append(x)
        ys.append(y)
    if len(ts) < 2:
        raise ValueError(f"{file}: a leader path needs at least 2 rows of t,x,y, found {len(ts)}")
    return LeaderPath.from_points(file.stem, ts, xs, ys)


def _floats(fields: list[str]) -> list[float] | None:
    try:
        return [float(f) for f in fields]
    except ValueError:
        return None
