"""What the UI shows, collected from the loop's ticks: the hand-off between the loop and the panels.

:class:`LiveState` is a tick sink. On the loop thread it only stores the tick and writes a few floats
into preallocated ring buffers (microseconds, one short lock); the panels read it from the UI thread
at their own rate. It also keeps what a tick alone cannot say: each radio's update rate (new stamps
per second), the loop's rate, and the chair's pose, from ground truth in the simulator or
dead-reckoned from the applied commands on a real chair (the scene needs a frame to draw in).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from recorder.model import TICK_PERIOD_S, Command, Pose2D, Tick

F64 = npt.NDArray[np.float64]

PLOT_SECONDS = 10.0
"""How much history the live plots show."""
MAX_STEP_S = 0.2
"""Dead reckoning counts at most this much motion across a gap in the ticks."""
TRAIL_POINTS = 300
"""Trail length (points, one every 5 ticks: 30 s)."""

_CHANNELS = ("t", "r1", "a1", "r2", "a2", "v_human", "w_human", "v_ctrl", "w_ctrl", "v", "w")


@dataclass(frozen=True)
class History:
    """The last ``PLOT_SECONDS`` of ticks, oldest first, one array per channel (NaN: no value)."""

    t: F64
    """Seconds relative to the newest tick (<= 0)."""
    r1: F64
    a1: F64
    r2: F64
    a2: F64
    v_human: F64
    w_human: F64
    v_ctrl: F64
    w_ctrl: F64
    v: F64
    w: F64


class _RateMeter:
    """Events per second over a sliding window of ``window_s`` wall seconds."""

    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self._times: deque[float] = deque()

    def hit(self, now: float) -> None:
        self._times.append(now)
        self._trim(now)

    def rate(self, now: float) -> float:
        self._trim(now)
        return len(self._times) / self.window_s

    def _trim(self, now: float) -> None:
        times = self._times
        while times and times[0] < now - self.window_s:
            times.popleft()


class LiveState:
    """Tick sink that the panels read. ``on_tick`` runs on the loop thread; the rest anywhere."""

    def __init__(self, capacity: int = round(PLOT_SECONDS / TICK_PERIOD_S)) -> None:
        self._lock = threading.Lock()
        self._capacity = capacity
        self._buffer = np.full((len(_CHANNELS), capacity), math.nan)
        self._count = 0
        self.tick: Tick | None = None
        self._loop_rate = _RateMeter()
        self._radio_rates = (_RateMeter(), _RateMeter())
        self._radio_stamps = [0, 0]
        self._odometry = Pose2D()
        self._last_t: float | None = None
        self._last_applied = Command()
        self._trail_chair: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self._trail_leader: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self._trail_estimate: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self.lateness_ms: deque[float] = deque(maxlen=250)
        self.ticked = threading.Event()
        """Set after every tick: the UI thread does its work right after a tick, when the loop sleeps."""

    # -- the loop thread --------------------------------------------------------------------------------

    def on_tick(self, tick: Tick) -> None:
        now = time.monotonic()
        t = tick.stamp_ns * 1e-9
        obs = tick.observation
        r1, r2 = obs.radios
        human = tick.human
        ctrl = tick.controller
        row = (
            t,
            r1.range_m if r1.range_valid else math.nan,
            r1.aoa_rad if r1.aoa_valid else math.nan,
            r2.range_m if r2.range_valid else math.nan,
            r2.aoa_rad if r2.aoa_valid else math.nan,
            human.v if human is not None else math.nan,
            human.omega if human is not None else math.nan,
            ctrl.v if ctrl is not None else math.nan,
            ctrl.omega if ctrl is not None else math.nan,
            tick.applied.v,
            tick.applied.omega,
        )
        with self._lock:
            self._buffer[:, self._count % self._capacity] = row
            self._count += 1
            self.tick = tick
            self.lateness_ms.append(tick.lateness_s * 1e3)
            self._loop_rate.hit(now)
            for k, reading in enumerate(obs.radios):
                if reading.stamp_ns and reading.stamp_ns != self._radio_stamps[k]:
                    self._radio_stamps[k] = reading.stamp_ns
                    self._radio_rates[k].hit(now)
            self._advance_pose(tick, t)
        self.ticked.set()

    def _advance_pose(self, tick: Tick, t: float) -> None:
        dt = 0.0 if self._last_t is None else min(max(t - self._last_t, 0.0), MAX_STEP_S)
        self._last_t = t
        previous, self._last_applied = self._last_applied, tick.applied
        if tick.truth is not None:
            chair = tick.truth.chair
            self._odometry = chair
        else:  # dead reckoning: the previous tick's command drove the chair until this one
            p = self._odometry
            yaw = p.yaw + previous.omega * dt
            self._odometry = Pose2D(
                p.x + previous.v * math.cos(yaw) * dt, p.y + previous.v * math.sin(yaw) * dt, yaw
            )
        if tick.index % 5 == 0:
            self._trail_chair.append((self._odometry.x, self._odometry.y))
            if tick.truth is not None:
                self._trail_leader.append((tick.truth.leader.x, tick.truth.leader.y))

    # -- readers -------------------------------------------------------------------------------------------

    @property
    def chair_pose(self) -> Pose2D:
        """The chair's pose in the scene's frame (ground truth, else dead-reckoned)."""
        with self._lock:
            return self._odometry

    def add_estimate(self, x: float, y: float) -> None:
        """Append a world-frame leader estimate to its trail (the scene computes it)."""
        with self._lock:
            self._trail_estimate.append((x, y))

    def trails(self) -> dict[str, list[tuple[float, float]]]:
        with self._lock:
            return {
                "chair": list(self._trail_chair),
                "leader": list(self._trail_leader),
                "estimate": list(self._trail_estimate),
            }

    def loop_rate_hz(self) -> float:
        with self._lock:
            return self._loop_rate.rate(time.monotonic())

    def radio_rates_hz(self) -> tuple[float, float]:
        with self._lock:
            now = time.monotonic()
            return self._radio_rates[0].rate(now), self._radio_rates[1].rate(now)

    def lateness_p99_ms(self) -> float:
        with self._lock:
            values = list(self.lateness_ms)
        return float(np.percentile(values, 99)) if values else 0.0

    def history(self) -> History:
        """The plot window, oldest first; times relative to the newest tick."""
        with self._lock:
            n = min(self._count, self._capacity)
            start = self._count - n
            idx = np.arange(start, self._count) % self._capacity
            data = self._buffer[:, idx].copy()
        if n:
            data[0] -= data[0, -1]
        return History(*data)

    @property
    def applied(self) -> Command:
        tick = self.tick
        return tick.applied if tick is not None else Command()


__all__ = ["PLOT_SECONDS", "History", "LiveState"]
