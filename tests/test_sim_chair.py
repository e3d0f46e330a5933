"""The chair: a unicycle behind a first-order lag with acceleration and speed limits."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.sim.chair import Chair, ChairConfig, ChairState

CFG = ChairConfig()
DT = 0.02


def run(chair: Chair, v: float, omega: float, seconds: float) -> None:
    chair.command(v, omega)
    for _ in range(round(seconds / DT)):
        chair.step(DT)


commands = st.lists(
    st.tuples(
        st.floats(-10.0, 10.0, allow_nan=False),
        st.floats(-10.0, 10.0, allow_nan=False),
        st.integers(1, 30),
        st.sampled_from([0.005, 0.02, 0.05, 0.2]),
    ),
    min_size=1,
    max_size=20,
)


@settings(max_examples=200, deadline=None)
@given(commands)
def test_any_command_sequence_stays_within_the_limits(sequence):
    chair = Chair()
    for v, omega, ticks, dt in sequence:
        chair.command(v, omega)
        for _ in range(ticks):
            before = chair.state
            chair.step(dt)
            after = chair.state
            assert -CFG.max_reverse_mps - 1e-12 <= after.v <= CFG.max_speed_mps + 1e-12
            assert abs(after.v) <= 1.2 + 1e-12
            assert abs(after.omega) <= CFG.max_yaw_rate_rps + 1e-12
            assert abs(after.v - before.v) <= CFG.max_accel_mps2 * dt + 1e-9
            assert abs(after.omega - before.omega) <= CFG.max_yaw_accel_rps2 * dt + 1e-9
            assert -math.pi < after.yaw <= math.pi


def test_small_step_follows_a_first_order_lag():
    chair = Chair()
    run(chair, 0.1, 0.0, CFG.time_constant_s)  # 0.5 m/s² at most: below the limit, pure lag
    assert chair.v == pytest.approx(0.1 * (1 - math.exp(-1.0)), rel=1e-6)
    run(chair, 0.1, 0.0, 5 * CFG.time_constant_s)
    assert chair.v == pytest.approx(0.1, rel=0.01)


def test_large_step_is_acceleration_limited():
    chair = Chair()
    run(chair, 1.2, 0.0, 0.5)
    assert chair.v == pytest.approx(CFG.max_accel_mps2 * 0.5, rel=1e-6)
    run(chair, 1.2, 0.0, 3.0)
    assert chair.v == pytest.approx(1.2, abs=1e-3)
    run(chair, 0.0, 3.0, 0.2)
    assert chair.omega == pytest.approx(CFG.max_yaw_accel_rps2 * 0.2, rel=1e-6)


def test_speed_commands_saturate():
    chair = Chair()
    chair.command(5.0, -5.0)
    assert chair.commanded == (CFG.max_speed_mps, -CFG.max_yaw_rate_rps)
    chair.command(-5.0, 5.0)
    assert chair.commanded == (-CFG.max_reverse_mps, CFG.max_yaw_rate_rps)


def test_non_finite_command_stops():
    chair = Chair()
    run(chair, 1.0, 0.5, 2.0)
    chair.command(math.nan, 0.2)
    assert chair.commanded == (0.0, 0.0)
    chair.command(0.2, math.inf)
    assert chair.commanded == (0.0, 0.0)


def test_constant_command_drives_a_circle():
    chair = Chair(start=ChairState(v=0.5, omega=0.5))
    chair.command(0.5, 0.5)
    for _ in range(700):  # a little over one full turn of radius v / omega = 1 m, centred at (0, 1)
        chair.step(DT)
        assert math.hypot(chair.x, chair.y - 1.0) == pytest.approx(1.0, abs=2e-5)
    assert chair.yaw == pytest.approx(0.5 * 700 * DT - 2 * math.pi)


def test_long_steps_are_split():
    a = Chair()
    b = Chair()
    a.command(1.0, 0.3)
    b.command(1.0, 0.3)
    a.step(1.0)
    for _ in range(50):
        b.step(0.02)
    for field in ("x", "y", "yaw", "v", "omega"):
        assert getattr(a.state, field) == pytest.approx(getattr(b.state, field), abs=1e-12)


def test_config_is_validated():
    with pytest.raises(ValueError, match="max_accel_mps2"):
        ChairConfig(max_accel_mps2=0.0)
    with pytest.raises(ValueError, match="time_constant_s"):
        ChairConfig(time_constant_s=-1.0)
    assert Chair(ChairConfig(time_constant_s=0.0, max_accel_mps2=100.0)).config.time_constant_s == 0.0
