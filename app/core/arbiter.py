"""The arbiter: who drives on this tick, given the mode, the operator and the controller.

* ``manual`` and ``shadow``: the operator. In ``shadow`` the policy still runs (the loop records its
  prediction beside the human's command), but it never reaches the actuator.
* ``autonomous`` (the policy) and ``baseline`` (the hand-tuned controller): the controller, until the
  operator's input leaves the dead zone. Then the operator takes over on that same tick (HG-DAgger
  style) and keeps control, every tick flagged as an intervention, until an explicit :meth:`resume`
  after they let go. A takeover never hands control back by itself.

The arbiter only picks; the safety layer decides what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from recorder.model import Command, Event, EventKind, Mode


@dataclass(frozen=True, slots=True)
class ArbiterConfig:
    takeover_v: float = 0.08
    """Operator |v| (m/s) beyond which they take over from a controller."""
    takeover_omega: float = 0.15
    """Operator |omega| (rad/s) beyond which they take over from a controller."""
    input_max_age_s: float = 0.25
    """Operator input older than this cannot start a takeover (it is not a live hand on the stick)."""


@dataclass(frozen=True, slots=True)
class Selection:
    command: Command | None
    """What should drive; ``None`` when nothing can (no controller loaded, no operator)."""
    human_drives: bool
    intervention: bool
    events: tuple[Event, ...] = ()


class Arbiter:
    def __init__(self, config: ArbiterConfig | None = None, mode: Mode = Mode.MANUAL) -> None:
        self.config = config or ArbiterConfig()
        self._mode = mode
        self._takeover = False
        self._resume_requested = False

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def takeover(self) -> bool:
        return self._takeover

    def set_mode(self, mode: Mode) -> tuple[Event, ...]:
        """Switch mode; an active takeover ends with it. Returns the events to record."""
        if mode is self._mode:
            return ()
        previous = self._mode
        self._mode = mode
        self._takeover = False
        self._resume_requested = False
        return (Event(EventKind.MODE_CHANGE, f"{previous.name.lower()} -> {mode.name.lower()}"),)

    def request_resume(self) -> None:
        """Ask to hand control back to the controller on the next tick.

        Refused (dropped) if the operator's input is still beyond the dead zone on that tick: they must
        let go first, then ask.
        """
        self._resume_requested = True

    def _beyond_dead_zone(self, command: Command) -> bool:
        cfg = self.config
        # NaN compares False: a non-finite operator command counts as a takeover, which safety stops.
        return not (abs(command.v) <= cfg.takeover_v and abs(command.omega) <= cfg.takeover_omega)

    def select(self, human: Command | None, human_age_s: float, controller: Command | None) -> Selection:
        if self._mode.human_drives:
            return Selection(human, human_drives=True, intervention=False)

        live = human is not None and math.isfinite(human_age_s) and human_age_s <= self.config.input_max_age_s
        active = live and human is not None and self._beyond_dead_zone(human)
        events: list[Event] = []
        if self._takeover and self._resume_requested:
            self._resume_requested = False
            if not active:
                self._takeover = False
                events.append(Event(EventKind.RESUME, self._mode.name.lower()))
        elif not self._takeover and active:
            self._takeover = True
            self._resume_requested = False
            events.append(Event(EventKind.TAKEOVER, self._mode.name.lower()))

        if self._takeover:
            return Selection(human, human_drives=True, intervention=True, events=tuple(events))
        return Selection(controller, human_drives=False, intervention=False, events=tuple(events))
