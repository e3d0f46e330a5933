"""Perturbed demonstrations: a slowly varying disturbance between the operator's command and the chair.

Behaviour cloning learns only the states the demonstrator visited. A policy that errs a little drifts
into states it never saw (the leader further off to the side, further behind) and errs more: the
compounding error of imitation. DART (Laskey et al., 2017) cures it at the source: inject noise into
what the chair executes while the demonstrator drives, so that it keeps correcting, and record its
*intended* command. The demonstrations then show how to recover from the errors a policy will make.

:class:`DisturbedBase` wraps the loop's actuator: the recorded command (human, applied) stays what the
operator and the safety layer decided; the chair executes that plus an Ornstein-Uhlenbeck disturbance on
forward speed and yaw rate (standard deviations and correlation time in :class:`DisturbanceConfig`).
A stop is never disturbed: when the safety layer (or the operator) says stop, the chair stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.ports import Base
from recorder.model import Command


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


class DisturbedBase:
    """A :class:`~app.ports.Base` that executes each command plus the current disturbance."""

    def __init__(self, base: Base, config: DisturbanceConfig, rng: np.random.Generator) -> None:
        self.base = base
        self.config = config
        self._rng = rng
        self._last_s: float | None = None
        self.speed = 0.0
        self.yaw_rate = 0.0

    def _advance(self, now_s: float) -> None:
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

    def apply(self, command: Command, now_s: float) -> None:
        self._advance(now_s)
        if command.v == 0.0 and command.omega == 0.0:
            self.base.apply(command, now_s)
            return
        self.base.apply(Command(command.v + self.speed, command.omega + self.yaw_rate), now_s)

    def close(self) -> None:
        self.base.close()


__all__ = ["DisturbanceConfig", "DisturbedBase"]
