"""Practice recoveries: the simulator's DART disturbance for a person demonstrating on a live chair.

The recommended demonstration recipe records perturbed demonstrations: the chair executes the
operator's command plus a slowly varying disturbance (:mod:`app.core.disturbance`: 0.15 m/s, 0.15 rad/s,
0.6 s correlation) while the recorded command stays the operator's intention, so the demonstrations
show how to recover from drifting off. In the simulator :class:`~app.sim.disturbance.DisturbedBase`
does it behind the safety layer; on a real chair nothing may get past that layer, so here the loop adds
the disturbance to the *operator's command before the safety layer* (``ControlLoop.step``): its speed
and acceleration limits, the e-stop, the watchdog and every stop bound what reaches the base.

:meth:`PracticeRecoveries.perturb` returns the command unchanged, never disturbed, when

* practice is off;
* the mode is not ``manual`` or ``shadow``, or the operator is not the one driving (a controller in
  ``autonomous`` / ``baseline``, and a takeover there: an intervention is never disturbed);
* the operator holds still (a command within :data:`STILL_V` / :data:`STILL_OMEGA` of zero) or has no
  live command (none, non-finite, or older than the watchdog): a stop stays a clean stop;
* the e-stop is latched.

Otherwise it adds the current disturbance, and never reverses the direction of travel the operator
asked for: a forward command stays forward or stops, a turn on the spot stays on the spot. The
recorded ``/cmd_vel/human`` is the operator's command as it came; ``/cmd_vel/applied`` is what the
chair was told. Switching on or off is posted to the loop (``ControlLoop.request_practice``) and
becomes a ``practice_on`` (the sizes as JSON in the detail) or ``practice_off`` event on that tick.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict

import numpy as np

from app.core.disturbance import DisturbanceConfig, OrnsteinUhlenbeck
from recorder.model import Command, Event, EventKind, Mode

STILL_V = 0.02
"""An operator command with |v| at most this (m/s) and |ω| at most :data:`STILL_OMEGA` holds still."""
STILL_OMEGA = 0.05
"""rad/s; see :data:`STILL_V`."""


class PracticeRecoveries:
    """The loop's opt-in disturbance of the operator's command. Owned by the loop thread.

    ``enabled`` and the current disturbance (``process.speed``, ``process.yaw_rate``) may be read from
    any thread (the status panel does); only the loop changes them.
    """

    def __init__(
        self, config: DisturbanceConfig | None = None, rng: np.random.Generator | None = None
    ) -> None:
        self.config = config or DisturbanceConfig()
        self.process = OrnsteinUhlenbeck(self.config, rng if rng is not None else np.random.default_rng(0))
        self.enabled = False

    def describe(self) -> str:
        """The sizes, as the ``practice_on`` event's detail and the session's ``practice`` metadata."""
        return json.dumps(asdict(self.config))

    def set_enabled(self, on: bool) -> tuple[Event, ...]:
        """Switch on or off (the loop thread, at the start of a tick); the event to record, if it changed.

        The disturbance starts from zero each time it is switched on, so it grows in gently.
        """
        if on == self.enabled:
            return ()
        self.enabled = on
        self.process.reset()
        if on:
            return (Event(EventKind.PRACTICE_ON, self.describe()),)
        return (Event(EventKind.PRACTICE_OFF),)

    def perturb(
        self,
        command: Command | None,
        now_s: float,
        *,
        mode: Mode,
        human_drives: bool,
        intervention: bool,
        human_fresh: bool,
        estopped: bool,
    ) -> Command | None:
        """The command the safety layer should get on this tick (see the module's rules)."""
        if not self.enabled:
            return command
        process = self.process
        process.advance(now_s)
        if (
            command is None
            or not mode.human_drives
            or not human_drives
            or intervention
            or not human_fresh
            or estopped
            or not (math.isfinite(command.v) and math.isfinite(command.omega))
            or (abs(command.v) <= STILL_V and abs(command.omega) <= STILL_OMEGA)
        ):
            return command
        v = command.v + process.speed
        if command.v > 0.0:
            v = max(v, 0.0)
        elif command.v < 0.0:
            v = min(v, 0.0)
        else:
            v = 0.0
        return Command(v, command.omega + process.yaw_rate)


__all__ = ["STILL_OMEGA", "STILL_V", "PracticeRecoveries"]
