"""The synthetic demonstrator: acts on the observation only, late, smoothly, and safely."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.core.controllers.base import Controller
from app.sim.demonstrator import Demonstrator, DemonstratorConfig
from app.sim.geometry import DEFAULT_MOUNTS, RadioMount
from recorder.model import STOP, TICK_PERIOD_S, Command, Observation, UwbReading

CFG = DemonstratorConfig()
OFFSET = CFG.perception.range_offset_m
DELAY_TICKS = round(CFG.reaction_delay_s / TICK_PERIOD_S)


def seen(px: float, py: float, extra: tuple[float, float] = (0.0, 0.0)) -> Observation:
    """What two radios with the typical bias show of a leader at chair-frame ``(px, py)``."""
    readings = []
    for mount, more in zip(DEFAULT_MOUNTS, extra, strict=True):
        r, a = mount.measure(px, py)
        readings.append(UwbReading(r + OFFSET + more, a, True, True, 0.01))
    return Observation((readings[0], readings[1]))


def mirrored(obs: Observation) -> Observation:
    a, b = obs.radios
    flip = [UwbReading(r.range_m, -r.aoa_rad, r.range_valid, r.aoa_valid, r.age_s) for r in (b, a)]
    return Observation((flip[0], flip[1]))


def settle(dem: Demonstrator, obs: Observation, seconds: float = 10.0) -> Command:
    cmd = STOP
    for _ in range(round(seconds / TICK_PERIOD_S)):
        cmd = dem.step(obs)
    return cmd


def test_it_is_a_controller():
    assert isinstance(Demonstrator(), Controller)


def test_no_readings_no_motion():
    dem = Demonstrator()
    for _ in range(100):
        assert dem.step(Observation()) == STOP
    assert dem.estimate is None


def test_it_reacts_a_reaction_time_late():
    dem = Demonstrator()
    out = [dem.step(seen(3.0, 0.0)) for _ in range(DELAY_TICKS + 5)]
    assert all(c == STOP for c in out[:DELAY_TICKS])
    assert out[DELAY_TICKS].v > 0.0


def test_the_gap_sets_the_speed():
    # Steady behind a leader at the follow distance: the reference walking speed.
    assert settle(Demonstrator(), seen(CFG.follow_distance_m, 0.0)).v == pytest.approx(1.0, abs=0.01)
    # At the standstill distance: stopped.
    assert settle(Demonstrator(), seen(CFG.standstill_distance_m, 0.0)).v == pytest.approx(0.0, abs=1e-6)
    # Far behind: flat out, never past the limit.
    cmd = settle(Demonstrator(), seen(10.0, 0.0))
    assert cmd.v == pytest.approx(1.2) and cmd.v <= 1.2


def test_it_backs_off_gently_when_the_leader_comes_too_close():
    cmd = settle(Demonstrator(), seen(0.5, 0.0))
    assert -CFG.max_reverse_mps - 1e-9 <= cmd.v < -0.1
    # Between the reverse and the standstill distance it waits.
    assert settle(Demonstrator(), seen(1.0, 0.0)).v == pytest.approx(0.0, abs=1e-6)


def test_it_steers_towards_the_leader_and_slows_when_they_are_aside():
    ahead = settle(Demonstrator(), seen(2.5, 0.0))
    left = settle(Demonstrator(), seen(2.5 * math.cos(0.6), 2.5 * math.sin(0.6)), 0.5)
    assert left.omega > 0.3
    assert left.v < ahead.v
    right = settle(Demonstrator(), seen(2.5 * math.cos(0.6), -2.5 * math.sin(0.6)), 0.5)
    assert right.omega == pytest.approx(-left.omega)


def test_commands_change_smoothly():
    dem = Demonstrator()
    prev = STOP
    for k in range(600):
        d = 3.0 if (k // 150) % 2 == 0 else 0.6  # the leader jumps far and near
        cmd = dem.step(seen(d, 0.5 * math.sin(k / 20)))
        assert abs(cmd.v - prev.v) <= CFG.max_decel_mps2 * TICK_PERIOD_S + 1e-9
        assert abs(cmd.omega - prev.omega) <= CFG.max_yaw_accel_rps2 * TICK_PERIOD_S + 1e-9
        assert abs(cmd.v) <= 1.2 and abs(cmd.omega) <= CFG.max_yaw_rate_rps
        prev = cmd


def test_taking_over_a_moving_chair_starts_from_its_motion():
    dem = Demonstrator()
    settle(dem, seen(3.0, 0.0))  # it would drive flat out straight ahead
    dem.take_over_from(0.3, -0.4)  # the chair it grabs crawls and turns right
    out = [dem.step(seen(3.0, 0.0)) for _ in range(DELAY_TICKS + 30)]
    assert out[0] == Command(0.3, -0.4)
    prev = out[0]
    for cmd in out[1:]:  # from there, at a person's rate, towards what it wants
        assert abs(cmd.v - prev.v) <= CFG.max_accel_mps2 * TICK_PERIOD_S + 1e-9
        assert abs(cmd.omega - prev.omega) <= CFG.max_yaw_accel_rps2 * TICK_PERIOD_S + 1e-9
        prev = cmd
    assert out[-1].v > 0.5 and out[-1].omega > -0.4


def test_lost_readings_hold_then_slow_to_a_stop():
    dem = Demonstrator()
    moving = settle(dem, seen(CFG.follow_distance_m, 0.0))
    out = [dem.step(Observation()) for _ in range(250)]
    hold = round(CFG.hold_s / TICK_PERIOD_S) + DELAY_TICKS
    assert all(c.v == pytest.approx(moving.v, abs=1e-6) for c in out[: hold - 1])
    assert out[hold + 10].v < moving.v
    assert out[-1].v == pytest.approx(0.0, abs=1e-6)
    # Stale readings count as lost.
    dem = Demonstrator()
    settle(dem, seen(CFG.follow_distance_m, 0.0))
    old = Observation(tuple(UwbReading(r.range_m, r.aoa_rad, True, True, 1.0) for r in seen(2.0, 0.0).radios))  # type: ignore[arg-type]
    stopped = settle(dem, old, 5.0)
    assert (stopped.v, stopped.omega) == pytest.approx((0.0, 0.0), abs=1e-6)


def test_an_nlos_burst_on_one_radio_does_not_make_it_chase():
    dem = Demonstrator()
    settle(dem, seen(CFG.follow_distance_m, 0.0))
    for extra in ((0.6, 0.0), (0.0, 0.4)):
        speeds = [dem.step(seen(CFG.follow_distance_m, 0.0, extra)).v for _ in range(40)]
        speeds += [dem.step(seen(CFG.follow_distance_m, 0.0)).v for _ in range(60)]
        assert max(abs(v - 1.0) for v in speeds) < 0.05


def test_it_re_acquires_after_a_long_gap():
    dem = Demonstrator()
    settle(dem, seen(3.0, 0.0))
    settle(dem, Observation(), 3.0)
    cmd = settle(dem, seen(CFG.standstill_distance_m, 0.0), 5.0)
    assert cmd.v == pytest.approx(0.0, abs=1e-3)
    estimate = dem.estimate
    assert estimate is not None and estimate[0] == pytest.approx(CFG.standstill_distance_m, abs=1e-3)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(0.3, 6.0), st.floats(-1.0, 1.0)), min_size=5, max_size=60))
def test_left_right_mirror_symmetry(track):
    """Swapping the radios and negating the angles mirrors the command: v the same, omega negated."""
    a = Demonstrator()
    b = Demonstrator()
    for d, bearing in track:
        obs = seen(d * math.cos(bearing), d * math.sin(bearing))
        for _ in range(5):
            ca = a.step(obs)
            cb = b.step(mirrored(obs))
            assert cb.v == pytest.approx(ca.v, abs=1e-9)
            assert cb.omega == pytest.approx(-ca.omega, abs=1e-9)


def test_deterministic_and_reset_forgets():
    track = [seen(2.0 + math.sin(k / 30), 0.3 * math.cos(k / 40)) for k in range(400)]
    a = Demonstrator()
    first = [a.step(o) for o in track]
    a.reset()
    assert a.estimate is None
    again = [a.step(o) for o in track]
    assert first == again == [Demonstrator().step(o) for o in track[:1]] + again[1:]


def test_config_is_validated():
    with pytest.raises(ValueError, match="follow_distance_m > standstill_distance_m"):
        DemonstratorConfig(follow_distance_m=1.0, standstill_distance_m=1.2)
    with pytest.raises(ValueError, match="tick_period_s"):
        DemonstratorConfig(tick_period_s=0.0)


def test_mounts_given_to_the_demonstrator_replace_the_configured_ones():
    mounts = (RadioMount(0.5, 0.3, 0.0), RadioMount(0.5, -0.3, 0.0))
    dem = Demonstrator(CFG, mounts)
    assert dem.config.perception.mounts == mounts
    assert dem.config.follow_distance_m == CFG.follow_distance_m
    assert Demonstrator().config.perception.mounts == DEFAULT_MOUNTS
