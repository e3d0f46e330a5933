"""A simulated operator who supervises a policy and takes over when it errs (HG-DAgger's expert).

While the policy drives in ``autonomous`` mode, :class:`TakeoverSupervisor` watches the scene as a
person beside the chair would (from ground truth: the leader's true bearing and distance, not the
radios) and says nothing. When the policy errs (the leader more than ``angle_deg`` off the chair's
heading, or the distance more than ``distance_m`` off the target, for ``react_s``), it takes over and
drives with the synthetic demonstrator's commands (computed from the radios, as in the
demonstrations, so that the corrections are labelled like the demonstrations). Once the error has
stayed below ``recovered_angle_deg`` / ``recovered_distance_m`` for ``recovered_s`` it lets go and
asks the loop to hand control back, as an operator would with the UI's "Resume policy".

The demonstrator steps on every tick, driving or not, so its filters are warm when it takes over.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from app.controllers.base import Controller
from app.ports import GroundTruthSource, HumanInput
from app.sim.geometry import wrap_angle
from recorder.model import TICK_PERIOD_S, Command, Observation


@dataclass(frozen=True)
class TakeoverConfig:
    target_distance_m: float = 1.8
    angle_deg: float = 15.0
    distance_m: float = 0.6
    react_s: float = 0.3
    """How long an error must last before the operator reacts."""
    recovered_angle_deg: float = 5.0
    recovered_distance_m: float = 0.25
    recovered_s: float = 1.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"TakeoverConfig.{name} must be a finite number >= 0, got {value!r}")


class TakeoverSupervisor:
    """A :class:`~app.ports.HumanSource` that intervenes on a driving policy. Bind it to a loop first."""

    def __init__(self, demonstrator: Controller, truth: GroundTruthSource, config: TakeoverConfig) -> None:
        self.demonstrator = demonstrator
        self.truth = truth
        self.config = config
        self._resume: Callable[[], None] | None = None
        self._driving = False
        self._bad_s = 0.0
        self._good_s = 0.0
        self.takeovers = 0
        self.command = Command()
        """The demonstrator's command on the latest tick, whether it drove or not."""
        demonstrator.reset()

    def bind(self, request_resume: Callable[[], None]) -> None:
        """``request_resume`` hands control back to the policy (``ControlLoop.request_resume``)."""
        self._resume = request_resume

    def errors(self) -> tuple[float, float] | None:
        """The policy's true (angle error in degrees, distance error in metres) now, if known."""
        truth = self.truth.ground_truth()
        if truth is None:
            return None
        chair, leader = truth.chair, truth.leader
        dx, dy = leader.x - chair.x, leader.y - chair.y
        angle = math.degrees(abs(wrap_angle(math.atan2(dy, dx) - chair.yaw)))
        return angle, abs(math.hypot(dx, dy) - self.config.target_distance_m)

    def stand_down(self) -> None:
        """Nothing to supervise (the operator drives anyway): the next error is timed afresh."""
        self._driving, self._bad_s, self._good_s = False, 0.0, 0.0

    def latest(self, now_s: float, observation: Observation) -> HumanInput | None:
        command = self.command = self.demonstrator.step(observation)
        errors = self.errors()
        if errors is None:
            return None
        cfg = self.config
        angle, distance = errors
        if not self._driving:
            bad = angle > cfg.angle_deg or distance > cfg.distance_m
            self._bad_s = self._bad_s + TICK_PERIOD_S if bad else 0.0
            if self._bad_s < cfg.react_s:
                return None
            self._driving, self._good_s = True, 0.0
            self.takeovers += 1
        good = angle < cfg.recovered_angle_deg and distance < cfg.recovered_distance_m
        self._good_s = self._good_s + TICK_PERIOD_S if good else 0.0
        if self._good_s >= cfg.recovered_s:
            # Let go: this tick still drives (a correction like the others), the loop hands control back
            # on the next, on which this operator gives no input at all.
            self._driving, self._bad_s = False, 0.0
            if self._resume is not None:
                self._resume()
        return HumanInput(command, now_s, "supervisor")


__all__ = ["TakeoverConfig", "TakeoverSupervisor"]
