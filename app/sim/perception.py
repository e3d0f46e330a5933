"""Perceiving the leader from the two radios alone: distance, bearing and their rates, robust to UWB faults.

A person driving behind a leader sees where the leader is; the synthetic demonstrator has only the
radios, and must not be fooled by what the radios get wrong more than a person would be. Raw readings
have three faults that matter for following:

1. **NLOS bursts** lengthen one radio's range by 0.2–0.8 m for up to a second. Averaged into the fused
   point, a burst looks like the leader stepping away, just when they may be stopping. Two radios
   normally agree on the leader's distance (each reading turned into a chair-frame point, their
   distances from the chair's origin differ only by noise and the devices' bias difference), and NLOS
   only ever *lengthens* a range: when they disagree by more than ``nlos_gate_m``, the longer one is
   left out of the fusion.
2. **Different device biases** (0.2–0.5 m each): when one radio is left out, the other's point is
   further or closer than the pair's mean by half their bias difference. That difference is learned
   while both radios agree (a slow average of the difference of their points' distances) and taken
   off the single radio's point, so leaving a radio out does not step the estimate.
3. **Noise and dropouts**: the fused point's distance and bearing are each tracked by an alpha-beta
   filter, which smooths them and yields their rates. A fused distance far *longer* than predicted (an
   NLOS burst on the only radio left) is skipped, coasting on the rate, for up to
   ``outlier_timeout_s``; one far *shorter* is never skipped (NLOS cannot shorten a range, and erring
   towards "closer" only makes the chair brake). A bearing far from its prediction (a mirrored or
   multipath angle) is skipped the same way. With no fresh reading the track holds; after
   ``reacquire_s`` without one it restarts from the next.

Everything is a function of the observations seen so far: a learned policy sees the same inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.sim.geometry import DEFAULT_MOUNTS, RadioMount, trilaterate
from recorder.model import TICK_PERIOD_S, Observation


@dataclass(frozen=True, slots=True)
class PerceptionConfig:
    """How the radios are fused and filtered into a percept of the leader."""

    mounts: tuple[RadioMount, RadioMount] = DEFAULT_MOUNTS
    range_offset_m: float = 0.35
    """Subtracted from every range: the middle of the UWB bias range (a person sees the real gap)."""
    max_reading_age_s: float = 0.1
    bandwidth_rps: float = 5.0
    """Natural frequency of the distance and bearing trackers (higher: less lag, more noise)."""
    damping: float = 0.8
    distance_gate_m: float = 0.2
    """A fused distance this much longer than predicted is skipped (for up to ``outlier_timeout_s``)."""
    bearing_gate_rad: float = 0.25
    outlier_timeout_s: float = 0.4
    nlos_gate_m: float = 0.25
    """Radios whose points' distances disagree by more than this (bias difference removed): NLOS."""
    bias_difference_s: float = 5.0
    """Time constant of the learned bias difference between the radios."""
    reacquire_s: float = 1.0


class AlphaBeta:
    """An alpha-beta filter: a value and its rate, from noisy samples at a fixed period.

    Gains from a second-order tracker's natural frequency ω and damping ζ: ``α = 2ζωΔt``,
    ``β = (ωΔt)²``; it follows a constant rate without lag. ``wrap`` treats the value as an angle.
    """

    __slots__ = ("alpha", "beta_over_dt", "dt", "rate", "value", "wrap")

    def __init__(self, dt: float, omega: float, zeta: float, wrap: bool = False) -> None:
        self.dt = dt
        self.alpha = min(2.0 * zeta * omega * dt, 1.0)
        self.beta_over_dt = (omega * dt) ** 2 / dt
        self.wrap = wrap
        self.value = 0.0
        self.rate = 0.0

    def start(self, value: float) -> None:
        self.value = value
        self.rate = 0.0

    def innovation(self, measured: float) -> float:
        """How far ``measured`` lies from the prediction for this sample."""
        error = measured - (self.value + self.rate * self.dt)
        if self.wrap:
            error = math.atan2(math.sin(error), math.cos(error))
        return error

    def coast(self) -> None:
        """No usable sample: move on the current rate."""
        self.value += self.rate * self.dt

    def correct(self, error: float) -> None:
        """Predict, then correct by an innovation from :meth:`innovation`."""
        value = self.value + self.rate * self.dt + self.alpha * error
        if self.wrap:
            value = math.atan2(math.sin(value), math.cos(value))
        self.value = value
        self.rate += self.beta_over_dt * error


class LeaderTracker:
    """Distance, bearing (from the chair's origin) and their rates, from each tick's observation."""

    def __init__(self, config: PerceptionConfig | None = None, tick_period_s: float = TICK_PERIOD_S) -> None:
        self.config = cfg = config or PerceptionConfig()
        self.dt = tick_period_s
        self._distance = AlphaBeta(tick_period_s, cfg.bandwidth_rps, cfg.damping)
        self._bearing = AlphaBeta(tick_period_s, cfg.bandwidth_rps, cfg.damping, wrap=True)
        self._max_rejects = round(cfg.outlier_timeout_s / tick_period_s)
        self._bias_gain = min(tick_period_s / cfg.bias_difference_s, 1.0)
        self.reset()

    def reset(self) -> None:
        self.tracking = False
        """Whether there is a track at all (a first reading has been seen since the last reset)."""
        self.stale_s = math.inf
        """Time since the last tick with a usable reading (0 on a tick that had one)."""
        self._rejects = 0
        self._bias_difference = 0.0
        self._paired = False

    @property
    def distance(self) -> float:
        return self._distance.value

    @property
    def distance_rate(self) -> float:
        return self._distance.rate

    @property
    def bearing(self) -> float:
        return self._bearing.value

    @property
    def bearing_rate(self) -> float:
        return self._bearing.rate

    def update(self, observation: Observation) -> bool:
        """Take one tick's observation; ``True`` when it held a usable reading of the leader."""
        point = self._fuse(observation)
        if point is None:
            self.stale_s += self.dt
            return False
        distance = math.hypot(point[0], point[1])
        bearing = math.atan2(point[1], point[0])
        if not self.tracking or self.stale_s > self.config.reacquire_s:
            self._distance.start(distance)
            self._bearing.start(bearing)
            self.tracking = True
            self._rejects = 0
        else:
            cfg = self.config
            e_d = self._distance.innovation(distance)
            e_b = self._bearing.innovation(bearing)
            if e_d > cfg.distance_gate_m or abs(e_b) > cfg.bearing_gate_rad:
                if self._rejects < self._max_rejects:
                    self._rejects += 1
                    self._distance.coast()
                    self._bearing.coast()
                    self.stale_s = 0.0
                    return True
                self._distance.start(distance)
                self._bearing.start(bearing)
            else:
                self._distance.correct(e_d)
                self._bearing.correct(e_b)
            self._rejects = 0
        self.stale_s = 0.0
        return True

    def _fuse(self, observation: Observation) -> tuple[float, float] | None:
        """The leader's chair-frame point from the radios this tick trusts, or ``None``."""
        cfg = self.config
        max_age = cfg.max_reading_age_s
        offset = cfg.range_offset_m
        p0: tuple[float, float] | None = None
        p1: tuple[float, float] | None = None
        r0 = r1 = -1.0
        reading = observation.radios[0]
        if reading.range_valid and reading.age_s <= max_age:
            r0 = reading.range_m - offset
            r0 = r0 if r0 > 0.0 else 0.0
            if reading.aoa_valid:
                p0 = cfg.mounts[0].to_chair(r0, reading.aoa_rad)
        reading = observation.radios[1]
        if reading.range_valid and reading.age_s <= max_age:
            r1 = reading.range_m - offset
            r1 = r1 if r1 > 0.0 else 0.0
            if reading.aoa_valid:
                p1 = cfg.mounts[1].to_chair(r1, reading.aoa_rad)
        if p0 is not None and p1 is not None:
            difference = math.hypot(p0[0], p0[1]) - math.hypot(p1[0], p1[1])
            if not self._paired:
                self._bias_difference = difference
                self._paired = True
            bias_difference = self._bias_difference
            disagreement = difference - bias_difference
            gate = cfg.nlos_gate_m
            # Learn the bias difference all the time, but an NLOS burst may only pull it by the gate.
            step = gate if disagreement > gate else (-gate if disagreement < -gate else disagreement)
            self._bias_difference += step * self._bias_gain
            if disagreement > gate:
                return _scaled(p1, 0.5 * bias_difference)
            if disagreement < -gate:
                return _scaled(p0, -0.5 * bias_difference)
            return 0.5 * (p0[0] + p1[0]), 0.5 * (p0[1] + p1[1])
        if p0 is not None:
            return _scaled(p0, -0.5 * self._bias_difference)
        if p1 is not None:
            return _scaled(p1, 0.5 * self._bias_difference)
        if r0 >= 0.0 and r1 >= 0.0:
            return trilaterate(cfg.mounts, r0, r1)
        return None


def _scaled(point: tuple[float, float], extra_m: float) -> tuple[float, float]:
    """``point`` moved ``extra_m`` further from the chair's origin along its bearing."""
    distance = math.hypot(point[0], point[1])
    if distance < 1e-9:
        return point
    scale = max(distance + extra_m, 0.0) / distance
    return point[0] * scale, point[1] * scale
