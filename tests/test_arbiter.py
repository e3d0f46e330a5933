from __future__ import annotations

import math

from app.core.arbiter import Arbiter
from recorder.model import Command, EventKind, Mode

IDLE = Command(0.0, 0.0)
PUSH = Command(0.6, 0.0)
POLICY = Command(0.9, 0.1)


def test_human_drives_in_manual_and_shadow():
    for mode in (Mode.MANUAL, Mode.SHADOW):
        arbiter = Arbiter(mode=mode)
        sel = arbiter.select(PUSH, 0.0, POLICY)
        assert sel.command == PUSH and sel.human_drives and not sel.intervention


def test_controller_drives_in_autonomous_while_the_operator_is_idle():
    arbiter = Arbiter(mode=Mode.AUTONOMOUS)
    sel = arbiter.select(IDLE, 0.0, POLICY)
    assert sel.command == POLICY and not sel.human_drives and not sel.intervention
    assert arbiter.select(None, math.inf, POLICY).command == POLICY


def test_takeover_on_the_same_tick_and_latched_until_resume():
    arbiter = Arbiter(mode=Mode.AUTONOMOUS)
    sel = arbiter.select(PUSH, 0.0, POLICY)
    assert sel.command == PUSH and sel.human_drives and sel.intervention
    assert [e.kind for e in sel.events] == [EventKind.TAKEOVER]
    released = arbiter.select(IDLE, 0.0, POLICY)
    assert released.command == IDLE and released.intervention, "letting go does not hand back control"
    gone = arbiter.select(None, math.inf, POLICY)
    assert gone.human_drives, "a lost operator stays in charge, so the watchdog stops the chair"
    arbiter.request_resume()
    back = arbiter.select(IDLE, 0.0, POLICY)
    assert back.command == POLICY and not back.intervention
    assert [e.kind for e in back.events] == [EventKind.RESUME]


def test_resume_is_refused_while_the_operator_still_pushes():
    arbiter = Arbiter(mode=Mode.BASELINE)
    arbiter.select(PUSH, 0.0, POLICY)
    arbiter.request_resume()
    assert arbiter.select(PUSH, 0.0, POLICY).intervention
    assert arbiter.select(IDLE, 0.0, POLICY).intervention, "the refused request is not kept for later"


def test_stale_operator_input_cannot_take_over():
    arbiter = Arbiter(mode=Mode.AUTONOMOUS)
    assert not arbiter.select(PUSH, 1.0, POLICY).intervention


def test_dead_zone_and_nonfinite_input():
    arbiter = Arbiter(mode=Mode.AUTONOMOUS)
    assert not arbiter.select(Command(0.05, 0.1), 0.0, POLICY).intervention
    assert arbiter.select(Command(math.nan, 0.0), 0.0, POLICY).intervention


def test_mode_change_ends_a_takeover_and_is_an_event():
    arbiter = Arbiter(mode=Mode.AUTONOMOUS)
    arbiter.select(PUSH, 0.0, POLICY)
    events = arbiter.set_mode(Mode.BASELINE)
    assert [e.kind for e in events] == [EventKind.MODE_CHANGE]
    assert events[0].detail == "autonomous -> baseline"
    assert not arbiter.takeover
    assert arbiter.set_mode(Mode.BASELINE) == ()
