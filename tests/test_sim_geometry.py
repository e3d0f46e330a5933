"""Frames, angle wrapping and fusing the two radios into an estimate of the leader."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.sim.geometry import (
    DEFAULT_MOUNTS,
    RadioMount,
    chair_to_world,
    estimate_leader,
    trilaterate,
    world_to_chair,
    wrap_angle,
)
from recorder.model import INVALID_READING, Observation, UwbReading

finite = st.floats(-50.0, 50.0, allow_nan=False)
angles = st.floats(-20.0, 20.0, allow_nan=False)


@given(angles)
def test_wrap_angle_lands_in_the_half_open_interval_and_keeps_the_direction(a: float):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_wrap_angle_edges():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(0.25) == 0.25


@given(finite, finite, angles, finite, finite)
def test_frames_round_trip(cx: float, cy: float, yaw: float, px: float, py: float):
    wx, wy = chair_to_world(cx, cy, yaw, px, py)
    assert world_to_chair(cx, cy, yaw, wx, wy) == pytest.approx((px, py), abs=1e-9)


def test_chair_frame_is_x_forward_y_left():
    assert chair_to_world(1.0, 2.0, math.pi / 2, 1.0, 0.0) == pytest.approx((1.0, 3.0))
    assert world_to_chair(0.0, 0.0, math.pi / 2, -1.0, 0.0) == pytest.approx((0.0, 1.0))


def noiseless(px: float, py: float, mounts=DEFAULT_MOUNTS, *, angles: bool = True) -> Observation:
    readings = []
    for mount in mounts:
        r, a = mount.measure(px, py)
        readings.append(UwbReading(r, a if angles else math.nan, True, angles, 0.0))
    return Observation((readings[0], readings[1]))


points = st.tuples(st.floats(0.5, 8.0), st.floats(-1.2, 1.2))  # in front of the radios, within ±~70°


@given(points)
def test_estimate_from_noiseless_range_and_angle_is_exact(p: tuple[float, float]):
    assert estimate_leader(noiseless(*p)) == pytest.approx(p, abs=1e-9)


@given(points)
def test_estimate_from_ranges_alone_trilaterates_in_front(p: tuple[float, float]):
    assert estimate_leader(noiseless(*p, angles=False)) == pytest.approx(p, abs=1e-6)


def test_estimate_with_one_radio():
    obs = noiseless(2.0, 0.5)
    left_only = Observation((obs.radios[0], INVALID_READING))
    right_only = Observation((INVALID_READING, obs.radios[1]))
    assert estimate_leader(left_only) == pytest.approx((2.0, 0.5))
    assert estimate_leader(right_only) == pytest.approx((2.0, 0.5))
    # One radio with an angle beats two with ranges only.
    mixed = Observation((obs.radios[0], UwbReading(obs.radios[1].range_m + 0.3, math.nan, True, False, 0.0)))
    assert estimate_leader(mixed) == pytest.approx((2.0, 0.5))


def test_estimate_is_none_without_direction_or_readings():
    obs = noiseless(2.0, 0.0, angles=False)
    assert estimate_leader(Observation((obs.radios[0], INVALID_READING))) is None
    assert estimate_leader(Observation()) is None


def test_estimate_ignores_stale_readings_and_subtracts_the_offset():
    obs = noiseless(3.0, 0.0)
    stale = Observation((obs.radios[0], UwbReading(obs.r2, obs.a2, True, True, age_s=0.5)))
    assert estimate_leader(stale, max_age_s=0.1) == pytest.approx((3.0, 0.0))
    assert estimate_leader(Observation((stale.radios[1], stale.radios[1])), max_age_s=0.1) is None
    far = noiseless(3.0, 0.0)
    biased = Observation(tuple(UwbReading(r.range_m + 0.4, r.aoa_rad, True, True, 0.0) for r in far.radios))  # type: ignore[arg-type]
    assert estimate_leader(biased, range_offset_m=0.4) == pytest.approx((3.0, 0.0), abs=1e-9)


def test_trilateration_degrades_instead_of_failing():
    # Circles that miss each other (range difference beyond the baseline): a point, not an error.
    x, y = trilaterate(DEFAULT_MOUNTS, 2.0, 3.0)
    assert math.isfinite(x) and math.isfinite(y)
    assert x >= DEFAULT_MOUNTS[0].x
    with pytest.raises(ValueError, match="same point"):
        trilaterate((RadioMount(0.0, 0.0), RadioMount(0.0, 0.0)), 1.0, 1.0)


def test_trilateration_picks_the_side_the_radios_face():
    backwards = (RadioMount(-0.35, 0.25, math.pi), RadioMount(-0.35, -0.25, math.pi))
    r0, _ = backwards[0].measure(-2.0, 0.3)
    r1, _ = backwards[1].measure(-2.0, 0.3)
    assert trilaterate(backwards, r0, r1) == pytest.approx((-2.0, 0.3), abs=1e-9)


def test_mount_measure_and_to_chair_are_inverse():
    mount = RadioMount(0.3, -0.2, 0.4)
    r, a = mount.measure(1.5, 2.0)
    assert mount.to_chair(r, a) == pytest.approx((1.5, 2.0))
    assert a == pytest.approx(math.atan2(2.2, 1.2) - 0.4)
