"""Human command sources that are not a person at a browser.

:class:`ScriptedOperator` lets any controller play the human: in simulation the synthetic
demonstrator drives ``manual`` sessions through it, so its commands are recorded as the human's, and
the loop's watchdog, arbiter and safety layer treat them exactly as they would a person's.
"""

from __future__ import annotations

from app.controllers.base import Controller
from app.ports import HumanInput
from recorder.model import Observation


class ScriptedOperator:
    """A :class:`~app.ports.HumanSource` that answers every tick with a controller's command."""

    def __init__(self, controller: Controller, source: str = "demonstrator") -> None:
        self.controller = controller
        self.source = source
        controller.reset()

    def latest(self, now_s: float, observation: Observation) -> HumanInput:
        return HumanInput(self.controller.step(observation), now_s, self.source)
