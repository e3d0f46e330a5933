"""A slowly varying disturbance of a velocity command: an Ornstein-Uhlenbeck process on (v, ω).

Behaviour cloning learns only the states the demonstrator visited. A policy that errs a little drifts
into states it never saw (the leader further off to the side, further behind) and errs more: the
compounding error of imitation. DART (Laskey et al., 2017) cures it at the source: inject noise into
what the chair executes while the demonstrator drives, so that it keeps correcting, and record its
*intended* command. The demonstrations then show how to recover from the errors a policy will make.

This module is the noise, and nothing else: :class:`DisturbanceConfig` (its size and pace) and
:class:`OrnsteinUhlenbeck` (the process, exact for any time step). Two places use it:

* the simulator's :class:`~app.sim.disturbance.DisturbedBase` wraps the actuator (after the safety
  layer; the recorded applied command stays what the safety layer decided);
* the loop's :class:`~app.core.practice.PracticeRecoveries` ("Practice recoveries" in the live UI) adds it
  to the operator's command *before* the safety layer, so a real chair stays within every limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class DisturbanceConfig:
    """The disturbance's size and pace.

    The defaults were chosen by closed-loop evaluation (``docs/results.md``, Table II): 0.15 m/s and
    0.15 rad/s, about a policy's own error, halved the LSTM's angle error on the square; twice the yaw
    disturbance helped the SVM there but cost the LSTM on the eight and the line.
    """

    speed_std_mps: float = 0.15
    yaw_rate_std_rps: float = 0.15
    correlation_time_s: float = 0.6

    def __post_init__(self) -> None:
        for name in ("speed_std_mps", "yaw_rate_std_rps"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"DisturbanceConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not self.correlation_time_s > 0.0:
            raise ValueError(
                f"DisturbanceConfig.correlation_time_s must be > 0, got {self.correlation_time_s}"
            )


class OrnsteinUhlenbeck:
    """Zero-mean, stationary standard deviations of ``config``, autocorrelation ``e^(-Δt/τ)``.

    :meth:`advance` moves it to a time (loop seconds); the first call, and any call that does not move
    time forward, leaves it where it is. It starts at zero (and :meth:`reset` puts it back there), so a
    disturbance switched on grows in over about one correlation time instead of jumping.
    """

    __slots__ = ("_last_s", "_rng", "config", "speed", "yaw_rate")

    def __init__(self, config: DisturbanceConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._last_s: float | None = None
        self.speed = 0.0
        """The current forward-speed disturbance, m/s."""
        self.yaw_rate = 0.0
        """The current yaw-rate disturbance, rad/s."""

    def reset(self) -> None:
        """Back to zero; the next :meth:`advance` only sets the time."""
        self._last_s = None
        self.speed = 0.0
        self.yaw_rate = 0.0

    def advance(self, now_s: float) -> None:
        last = self._last_s
        self._last_s = now_s
        if last is None or now_s <= last:
            return
        cfg = self.config
        decay = math.exp(-(now_s - last) / cfg.correlation_time_s)
        spread = math.sqrt(1.0 - decay * decay)
        dv, dw = self._rng.standard_normal(2)
        self.speed = self.speed * decay + cfg.speed_std_mps * spread * float(dv)
        self.yaw_rate = self.yaw_rate * decay + cfg.yaw_rate_std_rps * spread * float(dw)


__all__ = ["DisturbanceConfig", "OrnsteinUhlenbeck"]
