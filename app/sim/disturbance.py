"""Perturbed demonstrations: a slowly varying disturbance between the operator's command and the chair.

Behaviour cloning learns only the states the demonstrator visited; DART (Laskey et al., 2017) injects
noise into what the chair executes while the demonstrator drives, and records its *intended* command,
so the demonstrations show how to recover from the errors a policy will make (:mod:`app.core.disturbance`
says more, and holds the noise itself).

:class:`DisturbedBase` wraps the loop's actuator: the recorded command (human, applied) stays what the
operator and the safety layer decided; the chair executes that plus an Ornstein-Uhlenbeck disturbance on
forward speed and yaw rate (standard deviations and correlation time in :class:`DisturbanceConfig`).
A stop is never disturbed: when the safety layer (or the operator) says stop, the chair stops.

The live chair does not use this wrapper: it adds the same process to the operator's command *before*
the safety layer (:mod:`app.core.practice`), so every limit bounds what a real chair is told.
"""

from __future__ import annotations

import numpy as np

from app.core.disturbance import DisturbanceConfig, OrnsteinUhlenbeck
from app.core.ports import Base
from recorder.model import Command


class DisturbedBase:
    """A :class:`~app.core.ports.Base` that executes each command plus the current disturbance."""

    def __init__(self, base: Base, config: DisturbanceConfig, rng: np.random.Generator) -> None:
        self.base = base
        self.config = config
        self.process = OrnsteinUhlenbeck(config, rng)

    @property
    def speed(self) -> float:
        return self.process.speed

    @property
    def yaw_rate(self) -> float:
        return self.process.yaw_rate

    def apply(self, command: Command, now_s: float) -> None:
        process = self.process
        process.advance(now_s)
        if command.v == 0.0 and command.omega == 0.0:
            self.base.apply(command, now_s)
            return
        self.base.apply(Command(command.v + process.speed, command.omega + process.yaw_rate), now_s)

    def close(self) -> None:
        self.base.close()


__all__ = ["DisturbanceConfig", "DisturbedBase"]
