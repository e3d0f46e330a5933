"""The safety layer: whatever comes in, what goes out is finite, within limits, and stops when unsure."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.core.safety import SafetyConfig, SafetyInput, SafetyLayer, SafetyOutput
from recorder.model import Command, EventKind, TickFlag

DT = 0.02
CFG = SafetyConfig()


def drive(
    layer: SafetyLayer,
    cmd: Command | None,
    *,
    human: bool = False,
    age: float = 0.0,
    fresh: bool = True,
    leader_m: float = 2.0,
) -> SafetyOutput:
    return layer.filter(SafetyInput(cmd, human, age, fresh, leader_m), DT)


def settle(layer: SafetyLayer, cmd: Command | None, ticks: int = 200, **kw) -> Command:
    out = None
    for _ in range(ticks):
        out = drive(layer, cmd, **kw).command
    assert out is not None
    return out


def test_passes_a_reasonable_command_once_ramped():
    layer = SafetyLayer()
    out = settle(layer, Command(0.8, 0.3))
    assert out == Command(0.8, 0.3)
    assert drive(layer, Command(0.8, 0.3)).flags == TickFlag.NONE


def test_speed_limits_clip_and_flag():
    layer = SafetyLayer()
    out = settle(layer, Command(5.0, -9.0))
    assert out == Command(CFG.v_max, -CFG.omega_max)
    assert TickFlag.SPEED_LIMIT in drive(layer, Command(5.0, -9.0)).flags
    out = settle(layer, Command(-3.0, 0.0))
    assert out.v == pytest.approx(-CFG.v_reverse_max)


def test_acceleration_is_ramped_from_standstill():
    layer = SafetyLayer()
    first = drive(layer, Command(1.0, 2.0))
    assert first.command.v == pytest.approx(CFG.accel_max * DT)
    assert first.command.omega == pytest.approx(CFG.alpha_max * DT)
    assert TickFlag.ACCEL_LIMIT in first.flags


def test_slowing_uses_the_deceleration_limit():
    layer = SafetyLayer()
    settle(layer, Command(1.0, 0.0))
    out = drive(layer, Command(0.0, 0.0)).command
    assert out.v == pytest.approx(1.0 - CFG.decel_max * DT)


def test_estop_latches_until_explicit_reset():
    layer = SafetyLayer()
    settle(layer, Command(1.0, 0.5))
    layer.estop("test")
    result = drive(layer, Command(1.0, 0.5))
    assert result.command == Command(0.0, 0.0)
    assert TickFlag.ESTOP in result.flags
    assert [e.kind for e in result.events] == [EventKind.ESTOP]
    assert result.events[0].detail == "test"
    for _ in range(100):
        assert drive(layer, Command(1.0, 0.5)).command == Command(0.0, 0.0)
    layer.reset_estop()
    after = drive(layer, Command(1.0, 0.5))
    assert EventKind.ESTOP_RESET in [e.kind for e in after.events]
    assert after.command.v == pytest.approx(CFG.accel_max * DT), "motion resumes through the ramp"


def test_watchdog_stops_at_once_when_the_human_goes_quiet():
    layer = SafetyLayer()
    settle(layer, Command(1.0, 0.0), human=True, age=0.0)
    assert drive(layer, Command(1.0, 0.0), human=True, age=CFG.watchdog_s).command.v > 0.0
    late = drive(layer, Command(1.0, 0.0), human=True, age=CFG.watchdog_s + 0.001)
    assert late.command == Command(0.0, 0.0)
    assert TickFlag.WATCHDOG in late.flags
    assert [e.kind for e in late.events] == [EventKind.WATCHDOG]
    never = drive(layer, Command(1.0, 0.0), human=True, age=math.inf)
    assert never.command == Command(0.0, 0.0)
    back = drive(layer, Command(1.0, 0.0), human=True, age=0.0)
    assert EventKind.WATCHDOG_CLEARED in [e.kind for e in back.events]


def test_watchdog_does_not_apply_when_a_controller_drives():
    layer = SafetyLayer()
    out = settle(layer, Command(0.5, 0.0), human=False, age=math.inf)
    assert out == Command(0.5, 0.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_request_stops_and_reports(bad: float):
    layer = SafetyLayer()
    settle(layer, Command(1.0, 0.3))
    result = drive(layer, Command(bad, 0.1))
    assert result.command == Command(0.0, 0.0)
    assert TickFlag.NONFINITE_COMMAND in result.flags
    assert [e.kind for e in result.events] == [EventKind.NONFINITE_COMMAND]
    result = drive(layer, Command(0.1, bad))
    assert result.command == Command(0.0, 0.0)


def test_stale_uwb_holds_then_decelerates_when_a_controller_drives():
    layer = SafetyLayer()
    settle(layer, Command(1.0, 0.2))
    hold_ticks = round(CFG.uwb_hold_s / DT)
    first = drive(layer, Command(0.3, -1.0), fresh=False)
    assert first.command == Command(1.0, 0.2), "the last output is held, the request on stale data ignored"
    assert TickFlag.HOLDING in first.flags and TickFlag.STALE_UWB in first.flags
    assert [e.kind for e in first.events] == [EventKind.STALE_SENSOR]
    for _ in range(hold_ticks - 1):
        assert drive(layer, Command(0.3, -1.0), fresh=False).command == Command(1.0, 0.2)
    stopping = drive(layer, Command(0.3, -1.0), fresh=False)
    assert TickFlag.UWB_STOP in stopping.flags
    assert stopping.command.v == pytest.approx(1.0 - CFG.decel_max * DT)
    out = settle(layer, Command(0.3, -1.0), fresh=False)
    assert out == Command(0.0, 0.0)
    recovered = drive(layer, Command(0.3, 0.0), fresh=True)
    assert EventKind.SENSOR_RECOVERED in [e.kind for e in recovered.events]


def test_stale_uwb_does_not_stop_a_human_driver_but_is_flagged():
    layer = SafetyLayer()
    out = settle(layer, Command(0.7, 0.0), human=True, fresh=False)
    assert out == Command(0.7, 0.0)
    assert TickFlag.STALE_UWB in drive(layer, Command(0.7, 0.0), human=True, fresh=False).flags


def test_a_controller_whose_leader_is_too_far_stops():
    layer = SafetyLayer()
    settle(layer, Command(1.0, 0.3))
    far = CFG.leader_max_range_m + 0.5
    first = drive(layer, Command(1.0, 0.3), leader_m=far)
    assert TickFlag.LEADER_FAR in first.flags
    assert [e.kind for e in first.events] == [EventKind.LEADER_LOST]
    assert first.command.v == pytest.approx(1.0 - CFG.decel_max * DT)
    assert settle(layer, Command(1.0, 0.3), leader_m=far) == Command(0.0, 0.0)
    back = drive(layer, Command(1.0, 0.3), leader_m=2.0)
    assert TickFlag.LEADER_FAR not in back.flags
    assert [e.kind for e in back.events] == [EventKind.LEADER_FOUND]


def test_a_far_leader_does_not_stop_a_human_driver():
    layer = SafetyLayer()
    out = settle(layer, Command(0.7, 0.0), human=True, leader_m=CFG.leader_max_range_m * 3)
    assert out == Command(0.7, 0.0)


def test_no_request_ramps_to_a_stop():
    layer = SafetyLayer()
    settle(layer, Command(1.0, 1.0))
    result = drive(layer, None)
    assert TickFlag.NO_COMMAND in result.flags
    assert 0.0 < result.command.v < 1.0
    assert settle(layer, None, ticks=200) == Command(0.0, 0.0)


def test_nonpositive_or_nan_dt_is_safe():
    layer = SafetyLayer()
    assert layer.filter(SafetyInput(Command(1.0, 1.0), False, 0.0, True), -1.0).command == Command(0.0, 0.0)
    out = layer.filter(SafetyInput(Command(1.0, 1.0), False, 0.0, True), math.nan).command
    assert out.v == pytest.approx(CFG.accel_max * 0.1)


def test_config_rejects_nonsense():
    with pytest.raises(ValueError, match="v_max"):
        SafetyConfig(v_max=math.nan)
    with pytest.raises(ValueError, match="watchdog_s"):
        SafetyConfig(watchdog_s=0.0)


# -- property-based: any input sequence ---------------------------------------------------------------

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-3.0, max_value=3.0),
)
commands = st.one_of(st.none(), st.builds(Command, floats, floats))
steps = st.tuples(
    commands,
    st.booleans(),  # human drives
    st.one_of(st.floats(min_value=0.0, max_value=1.0), st.just(math.inf), st.just(math.nan)),
    st.booleans(),  # uwb fresh
    st.one_of(st.just(DT), st.floats(min_value=-1.0, max_value=1.0), st.just(math.nan)),
    st.sampled_from(["none", "estop", "reset"]),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(steps, min_size=1, max_size=60))
def test_whatever_comes_in_what_goes_out_is_within_limits(sequence):
    layer = SafetyLayer()
    previous = Command(0.0, 0.0)
    for cmd, human, age, fresh, dt, action in sequence:
        if action == "estop":
            layer.estop()
        elif action == "reset":
            layer.reset_estop()
        result = layer.filter(SafetyInput(cmd, human, age, fresh), dt)
        out = result.command
        assert math.isfinite(out.v) and math.isfinite(out.omega)
        assert -CFG.v_reverse_max - 1e-12 <= out.v <= CFG.v_max + 1e-12
        assert abs(out.omega) <= CFG.omega_max + 1e-12
        hard_stop = result.flags & (TickFlag.ESTOP | TickFlag.WATCHDOG | TickFlag.NONFINITE_COMMAND)
        if hard_stop:
            assert out == Command(0.0, 0.0)
        else:
            step_dt = 0.1 if not math.isfinite(dt) else min(max(dt, 0.0), 0.1)
            assert abs(out.v - previous.v) <= max(CFG.accel_max, CFG.decel_max) * step_dt + 1e-9
            assert abs(out.omega - previous.omega) <= CFG.alpha_max * step_dt + 1e-9
        if layer.estopped:
            assert out == Command(0.0, 0.0)
        if human and not (age <= CFG.watchdog_s):
            assert out == Command(0.0, 0.0)
        previous = out
