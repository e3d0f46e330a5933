"""The simulator's person at the chair, for ``followme demo --operator simulated``.

With it the whole loop runs with nobody at the keyboard: the simulated operator drives like the
synthetic demonstrator whenever a person would drive (``manual``, ``shadow``), so pressing Record
records a demonstration; while a controller drives (``autonomous``, ``baseline``) it supervises as
:class:`~app.sim.takeover.TakeoverSupervisor` and takes over when the controller errs, then hands
back with "Resume policy", so the session records interventions as in a DAgger round.

A browser operator always comes first: while someone holds the deadman their command is the human
command on that tick (and beyond the dead zone it takes over from a controller). A takeover a person
started is theirs to end: after they let go the simulated operator stays out of it, the chair waits,
until they press "Resume policy". The simulated operator's demonstrator steps on every tick either
way, so its filters are warm whenever it drives.
"""

from __future__ import annotations

from collections.abc import Callable

from app.core.ports import HumanInput, HumanSource
from app.sim.takeover import TakeoverSupervisor
from recorder.model import Mode, Observation


class SimulatedOperator:
    """A :class:`~app.core.ports.HumanSource`: the browser operator if present, else the simulated one."""

    def __init__(
        self,
        browser: HumanSource,
        supervisor: TakeoverSupervisor,
        mode: Callable[[], Mode],
        takeover: Callable[[], bool],
    ) -> None:
        """``mode`` and ``takeover``: the loop's current mode and whether a takeover is active."""
        self.browser = browser
        self.supervisor = supervisor
        self._mode = mode
        self._takeover = takeover
        self._person_took_over = False

    def latest(self, now_s: float, observation: Observation) -> HumanInput | None:
        person = self.browser.latest(now_s, observation)
        if self._mode().human_drives:
            self._person_took_over = False
            self._step_aside(now_s, observation)
            return (
                person if person is not None else HumanInput(self.supervisor.command, now_s, "demonstrator")
            )
        if person is not None:
            self._person_took_over = True
        elif not (self._person_took_over and self._takeover()):
            self._person_took_over = False
            return self.supervisor.latest(now_s, observation)
        # the person drives, or their takeover waits for their "Resume policy" (None: the chair stops)
        self._step_aside(now_s, observation)
        return person

    def _step_aside(self, now_s: float, observation: Observation) -> None:
        """Not supervising this tick: its error timers start afresh, its demonstrator still steps."""
        self.supervisor.stand_down()
        self.supervisor.latest(now_s, observation)


__all__ = ["SimulatedOperator"]
