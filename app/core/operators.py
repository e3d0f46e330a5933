"""Human command sources that are not a person at a browser, and their combination.

:class:`ScriptedOperator` lets any controller play the human: in simulation the synthetic
demonstrator drives ``manual`` sessions through it, so its commands are recorded as the human's, and
the loop's watchdog, arbiter and safety layer treat them exactly as they would a person's.
:class:`FirstOf` puts sources in order of precedence (a browser operator, then the chair's joystick).
"""

from __future__ import annotations

from app.core.controllers.base import Controller
from app.core.ports import HumanInput, HumanSource
from recorder.model import Observation


class ScriptedOperator:
    """A :class:`~app.core.ports.HumanSource` that answers every tick with a controller's command."""

    def __init__(self, controller: Controller, source: str = "demonstrator") -> None:
        self.controller = controller
        self.source = source
        controller.reset()

    def latest(self, now_s: float, observation: Observation) -> HumanInput:
        return HumanInput(self.controller.step(observation), now_s, self.source)


class FirstOf:
    """The first of ``sources`` with a fresh command this tick (each asked in turn).

    A source whose latest command is older than ``max_age_s`` (the loop's watchdog) is passed over,
    so a browser whose link froze while holding the deadman does not silence the chair's own stick.
    """

    def __init__(self, *sources: HumanSource, max_age_s: float = 0.25) -> None:
        self.sources = sources
        self.max_age_s = max_age_s

    def latest(self, now_s: float, observation: Observation) -> HumanInput | None:
        for source in self.sources:
            found = source.latest(now_s, observation)
            if found is not None and now_s - found.received_s <= self.max_age_s:
                return found
        return None
