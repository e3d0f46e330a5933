"""Closed-loop metrics (``app.evaluation.metrics``) on hand-built sessions with known geometry.

Every session here is built with :func:`recorder.arrays.empty_arrays` and filled in tick by tick on a
20 ms grid, so each figure has an exact expected value; one test records a real simulated session and
checks the metrics against the simulator's own ground-truth summary.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from app.evaluation.metrics import SAFETY_STOP_FLAGS, RunMetrics, aggregate, run_metrics, run_series
from app.simulate import SimulateConfig, run_simulation
from recorder.arrays import SessionArrays, empty_arrays
from recorder.model import TickFlag
from recorder.reader import read_session

F64 = npt.NDArray[np.float64]

START_NS = 1_700_000_000_000_000_000
PERIOD_NS = 20_000_000
DT = 0.02
MOUNT_1 = (0.35, 0.25)
MOUNT_2 = (0.35, -0.25)
"""The default radio mounts (radio 1 left, radio 2 right), assumed when a session does not record them."""


def grid(rows: int) -> SessionArrays:
    """An all-absent session of ``rows`` contiguous ticks on the 20 ms grid."""
    arrays = empty_arrays("synthetic.mcap", rows)
    k = np.arange(rows)
    arrays.stamp_ns[:] = START_NS + k * PERIOD_NS
    arrays.t[:] = k * DT
    arrays.index[:] = k
    return arrays


def wrap(angle: F64) -> F64:
    return np.asarray(np.arctan2(np.sin(angle), np.cos(angle)), dtype=np.float64)


def with_truth(arrays: SessionArrays, chair: F64, leader: F64) -> SessionArrays:
    """Set ground truth on every row: ``chair`` and ``leader`` are ``(N, 3)`` world poses."""
    arrays.chair_pose[:] = chair
    arrays.leader_pose[:] = leader
    arrays.truth_valid[:] = True
    return arrays


def poses(x: npt.ArrayLike, y: npt.ArrayLike, yaw: npt.ArrayLike = 0.0) -> F64:
    """``(N, 3)`` world poses; the heading is stored wrapped into (-π, π] as the recorder does."""
    xs = np.asarray(x, np.float64)
    out = np.zeros((xs.shape[0], 3))
    out[:, 0], out[:, 1] = xs, np.asarray(y, np.float64)
    out[:, 2] = wrap(np.broadcast_to(np.asarray(yaw, np.float64), xs.shape))
    return out


def offset_leader(chair: F64, forward: float, left: float) -> F64:
    """A leader at a fixed ``(forward, left)`` offset in the chair's frame."""
    c, s = np.cos(chair[:, 2]), np.sin(chair[:, 2])
    return poses(chair[:, 0] + c * forward - s * left, chair[:, 1] + s * forward + c * left, chair[:, 2])


def straight_run(rows: int, speed: float) -> SessionArrays:
    """The chair driving along +x at ``speed``, the leader 2 m ahead and 1 m to the left."""
    t = np.arange(rows) * DT
    chair = poses(speed * t, np.zeros(rows))
    return with_truth(grid(rows), chair, offset_leader(chair, 2.0, 1.0))


def set_uwb(arrays: SessionArrays, rows: slice, radio: int, mount: tuple[float, float], px: float, py: float):
    """Radio ``radio`` (0 or 1) at ``mount`` sees a leader at chair-frame ``(px, py)`` on ``rows``."""
    dx, dy = px - mount[0], py - mount[1]
    arrays.ranges[rows, radio] = math.hypot(dx, dy)
    arrays.aoas[rows, radio] = math.atan2(dy, dx)
    arrays.range_valid[rows, radio] = True
    arrays.aoa_valid[rows, radio] = True
    arrays.uwb_age[rows, radio] = 0.01


# -- geometry and motion from ground truth ---------------------------------------------------------------


def test_straight_following_gives_the_exact_distance_angle_and_speed() -> None:
    rows, speed = 250, 1.2
    metrics = run_metrics(straight_run(rows, speed))

    assert metrics.geometry_source == "ground_truth" and metrics.motion_source == "ground_truth"
    assert metrics.ticks == rows
    assert metrics.duration_s == pytest.approx(rows * DT)
    assert metrics.distance_mean_m == pytest.approx(math.sqrt(5.0))
    assert metrics.min_distance_m == pytest.approx(math.sqrt(5.0))
    assert metrics.max_distance_m == pytest.approx(math.sqrt(5.0))
    assert metrics.angle_mae_deg == pytest.approx(math.degrees(math.atan2(1.0, 2.0)))
    assert metrics.angle_max_deg == pytest.approx(math.degrees(math.atan2(1.0, 2.0)))
    assert metrics.speed_mean == pytest.approx(speed)
    assert metrics.speed_std == pytest.approx(0.0, abs=1e-9)
    assert metrics.yaw_rate_mean == pytest.approx(0.0, abs=1e-12)
    assert metrics.accel_rms == pytest.approx(0.0, abs=1e-6)
    assert metrics.jerk_rms == pytest.approx(0.0, abs=1e-3)
    assert metrics.out_of_view_s == 0.0
    assert metrics.safety_stop_ticks == 0 and metrics.interventions == 0


def test_the_angle_offset_is_signed_positive_to_the_left() -> None:
    rows = 50
    chair = poses(np.zeros(rows), np.zeros(rows), 0.7)
    left = run_series(with_truth(grid(rows), chair, offset_leader(chair, 2.0, 1.0)))
    right = run_series(with_truth(grid(rows), chair, offset_leader(chair, 2.0, -1.0)))

    np.testing.assert_allclose(left.angle_offset_deg, math.degrees(math.atan2(1.0, 2.0)))
    np.testing.assert_allclose(right.angle_offset_deg, -math.degrees(math.atan2(1.0, 2.0)))
    np.testing.assert_allclose(left.distance_m, math.sqrt(5.0))
    np.testing.assert_allclose(left.chair_xy, chair[:, :2])
    np.testing.assert_allclose(left.leader_xy, offset_leader(chair, 2.0, 1.0)[:, :2])


def test_the_first_tick_has_no_speed_and_the_first_two_no_acceleration() -> None:
    series = run_series(straight_run(10, 1.0))

    assert np.isnan(series.speed_mps[0]) and np.isfinite(series.speed_mps[1:]).all()
    assert np.isnan(series.accel_mps2[:2]).all() and np.isfinite(series.accel_mps2[2:]).all()
    assert np.isnan(series.jerk_mps3[:3]).all() and np.isfinite(series.jerk_mps3[3:]).all()
    assert series.period_s == pytest.approx(DT)


def test_constant_acceleration_is_the_rms_acceleration_with_no_jerk() -> None:
    rows, accel = 300, 0.4
    t = np.arange(rows) * DT
    chair = poses(0.5 * accel * t**2, np.zeros(rows))
    arrays = with_truth(grid(rows), chair, offset_leader(chair, 2.0, 0.0))
    series = run_series(arrays)
    metrics = run_metrics(series)

    # the speed over tick k is the mean over (t[k-1], t[k]]: accel * (t[k] - DT / 2)
    np.testing.assert_allclose(series.speed_mps[1:], accel * (t[1:] - DT / 2), atol=1e-9)
    np.testing.assert_allclose(series.accel_mps2[2:], accel, atol=1e-6)
    assert metrics.accel_rms == pytest.approx(accel, rel=1e-6)
    assert metrics.jerk_rms == pytest.approx(0.0, abs=1e-3)
    assert metrics.speed_mean == pytest.approx(float(np.mean(accel * (t[1:] - DT / 2))))
    assert metrics.distance_mean_m == pytest.approx(2.0)
    assert metrics.angle_mae_deg == pytest.approx(0.0, abs=1e-9)


def test_turning_on_the_spot_gives_the_yaw_rate() -> None:
    rows, rate = 200, 0.5
    t = np.arange(rows) * DT
    chair = poses(np.zeros(rows), np.zeros(rows), rate * t)
    metrics = run_metrics(with_truth(grid(rows), chair, offset_leader(chair, 1.5, 0.0)))

    assert metrics.yaw_rate_mean == pytest.approx(rate)
    assert metrics.yaw_rate_std == pytest.approx(0.0, abs=1e-9)
    assert metrics.yaw_accel_rms == pytest.approx(0.0, abs=1e-6)
    assert metrics.yaw_jerk_rms == pytest.approx(0.0, abs=1e-3)
    assert metrics.speed_mean == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("rate", [0.5, -0.5])
def test_a_heading_crossing_pi_is_no_yaw_rate_spike(rate: float) -> None:
    """Driving an arc whose heading crosses ±π (stored wrapped in (-π, π]) keeps speed and yaw rate."""
    rows, speed = 200, 1.0
    t = np.arange(rows) * DT
    yaw0 = math.copysign(math.pi - 0.3, rate)
    yaw = yaw0 + rate * t  # crosses ±π after 0.6 s
    radius = speed / rate
    x = radius * (np.sin(yaw) - math.sin(yaw0))
    y = -radius * (np.cos(yaw) - math.cos(yaw0))
    chair = poses(x, y, yaw)
    assert (np.abs(np.diff(chair[:, 2])) > math.pi).any(), "the stored heading really wraps"
    series = run_series(with_truth(grid(rows), chair, offset_leader(chair, 2.0, 0.5)))
    metrics = run_metrics(series)

    np.testing.assert_allclose(series.yaw_rate_rps[1:], rate, atol=1e-9)
    # the chord of an arc is a little shorter than the arc: 2 R sin(w dt / 2) / dt
    chord_speed = 2.0 * abs(radius) * math.sin(abs(rate) * DT / 2) / DT
    np.testing.assert_allclose(series.speed_mps[1:], chord_speed, atol=1e-9)
    assert metrics.yaw_rate_mean == pytest.approx(rate)
    assert metrics.yaw_accel_rms == pytest.approx(0.0, abs=1e-6)
    assert metrics.accel_rms == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(series.angle_offset_deg, math.degrees(math.atan2(0.5, 2.0)), atol=1e-9)


def test_a_gap_in_the_stamps_is_not_differentiated() -> None:
    """One tick missing (a 40 ms stamp step): no speed, acceleration or jerk across it."""
    full, speed, missing = 101, 1.0, 50
    t_full = np.arange(full) * DT
    keep = np.arange(full) != missing
    chair = poses(speed * t_full, np.zeros(full))[keep]
    arrays = with_truth(grid(full - 1), chair, offset_leader(chair, 2.0, 0.0))
    arrays.stamp_ns[:] = START_NS + np.flatnonzero(keep) * PERIOD_NS
    arrays.t[:] = t_full[keep]
    arrays.index[:] = np.flatnonzero(keep)
    series = run_series(arrays)
    metrics = run_metrics(series)

    after = missing  # the row right after the gap
    assert series.period_s == pytest.approx(DT)
    assert np.isnan(series.speed_mps[after])  # 2 ticks of travel over one period would read 2x the speed
    assert np.isnan(series.accel_mps2[after : after + 2]).all()
    assert np.isnan(series.jerk_mps3[after : after + 3]).all()
    assert np.isfinite(series.speed_mps[after + 1 :]).all()
    assert np.nanmax(series.speed_mps) == pytest.approx(speed)
    assert metrics.speed_mean == pytest.approx(speed)
    assert metrics.accel_rms == pytest.approx(0.0, abs=1e-6)
    assert metrics.jerk_rms == pytest.approx(0.0, abs=1e-3)
    assert metrics.ticks == full - 1
    assert metrics.duration_s == pytest.approx(full * DT)


def test_a_speed_change_across_a_gap_is_no_acceleration_spike() -> None:
    """The chair stops during a recording gap of 1 s: the jump in speed is not an acceleration."""
    before, after = 50, 50
    x_before = 1.0 * np.arange(before) * DT
    x_after = np.full(after, x_before[-1] + 0.5)  # standing still after the gap
    chair = poses(np.concatenate([x_before, x_after]), np.zeros(before + after))
    arrays = with_truth(grid(before + after), chair, offset_leader(chair, 2.0, 0.0))
    arrays.stamp_ns[before:] += 1_000_000_000
    arrays.t[before:] += 1.0
    metrics = run_metrics(arrays)

    assert metrics.accel_rms == pytest.approx(0.0, abs=1e-6)
    assert metrics.speed_mean == pytest.approx((before - 1) * 1.0 / (before - 1 + after - 1))


def test_distance_mae_against_a_target_and_none_without_one() -> None:
    rows = 100
    chair = poses(np.zeros(rows), np.zeros(rows))
    ahead = np.where(np.arange(rows) % 2 == 0, 1.5, 2.5)
    leader = poses(ahead, np.zeros(rows))
    arrays = with_truth(grid(rows), chair, leader)

    with_target = run_metrics(arrays, target_distance_m=2.0)
    assert with_target.distance_mean_m == pytest.approx(2.0)
    assert with_target.distance_mae_m == pytest.approx(0.5)
    assert with_target.target_distance_m == 2.0
    assert run_metrics(arrays, target_distance_m=1.0).distance_mae_m == pytest.approx(1.0)
    assert with_target.as_dict()["distance_mae_m"] == pytest.approx(0.5)

    without = run_metrics(arrays)
    assert math.isnan(without.distance_mae_m)
    as_dict = without.as_dict()
    assert as_dict["distance_mae_m"] is None and as_dict["target_distance_m"] is None
    assert as_dict["distance_mean_m"] == pytest.approx(2.0)
    assert as_dict["ticks"] == rows and as_dict["geometry_source"] == "ground_truth"
    json.dumps(as_dict, allow_nan=False)  # JSON-ready


# -- out of view -----------------------------------------------------------------------------------------


def test_a_leader_behind_the_chair_is_out_of_view_for_that_long() -> None:
    rows, behind = 100, 30
    chair = poses(np.zeros(rows), np.zeros(rows), 0.4)
    leader = np.concatenate(
        [offset_leader(chair[:behind], -2.0, 0.0), offset_leader(chair[behind:], 2.0, 0.0)]
    )
    series = run_series(with_truth(grid(rows), chair, leader))
    metrics = run_metrics(series)

    np.testing.assert_array_equal(series.out_of_view, np.arange(rows) < behind)
    assert metrics.out_of_view_s == pytest.approx(behind * DT)


def test_out_of_view_is_judged_in_the_chair_frame() -> None:
    """The leader at world (2, 0) is ahead of a chair facing +x and behind one facing -x."""
    rows = 20
    leader = poses(np.full(rows, 2.0), np.zeros(rows))
    facing_x = poses(np.zeros(rows), np.zeros(rows), 0.0)
    facing_back = poses(np.zeros(rows), np.zeros(rows), math.pi)
    facing_left = poses(np.zeros(rows), np.zeros(rows), math.pi / 2)

    assert run_metrics(with_truth(grid(rows), facing_x, leader)).out_of_view_s == 0.0
    assert run_metrics(with_truth(grid(rows), facing_back, leader)).out_of_view_s == pytest.approx(rows * DT)
    # the leader 2 m to the right: 101° off the right radio's boresight, past the default 65°
    assert run_metrics(with_truth(grid(rows), facing_left, leader)).out_of_view_s == pytest.approx(rows * DT)


def test_the_recorded_field_of_view_and_mounts_are_honoured() -> None:
    rows = 50
    chair = poses(np.zeros(rows), np.zeros(rows))
    bearing = math.radians(30.0)
    leader = offset_leader(chair, 3.0 * math.cos(bearing), 3.0 * math.sin(bearing))
    arrays = with_truth(grid(rows), chair, leader)
    arrays.metadata["radio_mounts"] = json.dumps([{"x": 0.0, "y": 0.0, "yaw": 0.0}])

    assert run_metrics(arrays).out_of_view_s == 0.0  # default half field of view 65°
    arrays.metadata["sensor_model"] = json.dumps({"fov_rad": math.radians(20.0)})
    assert run_metrics(arrays).out_of_view_s == pytest.approx(rows * DT)
    arrays.metadata["sensor_model"] = json.dumps({"fov_rad": math.radians(31.0)})
    assert run_metrics(arrays).out_of_view_s == 0.0

    # a radio turned 30° to the left looks straight at the leader, even with a narrow field of view
    arrays.metadata["sensor_model"] = json.dumps({"fov_rad": math.radians(5.0)})
    arrays.metadata["radio_mounts"] = json.dumps([{"x": 0.0, "y": 0.0, "yaw": bearing}])
    assert run_metrics(arrays).out_of_view_s == 0.0
    # and one facing backwards sees a leader behind the chair
    arrays.metadata["radio_mounts"] = json.dumps([{"x": 0.0, "y": 0.0, "yaw": math.pi}])
    assert run_metrics(arrays).out_of_view_s == pytest.approx(rows * DT)
    arrays.leader_pose[:] = offset_leader(chair, -3.0, 0.0)
    assert run_metrics(arrays).out_of_view_s == 0.0


def test_the_simulators_metadata_is_understood() -> None:
    """The simulator writes ``sensor_model`` with its ``fov_rad``: a narrow one is honoured."""
    rows = 20
    chair = poses(np.zeros(rows), np.zeros(rows))
    arrays = with_truth(grid(rows), chair, offset_leader(chair, 3.0, 1.5))  # 25° and 33° off the radios
    arrays.metadata["radio_mounts"] = json.dumps(
        [{"x": 0.35, "y": 0.25, "yaw": 0.0}, {"x": 0.35, "y": -0.25, "yaw": 0.0}]
    )
    assert run_metrics(arrays).out_of_view_s == 0.0  # within the default 65°
    arrays.metadata["sensor_model"] = json.dumps({"fov_rad": math.radians(20.0), "outside_fov": "mirror"})
    assert run_metrics(arrays).out_of_view_s == pytest.approx(rows * DT)


# -- safety stops and interventions ----------------------------------------------------------------------


def test_safety_stops_count_the_stopping_flags_only() -> None:
    flags = (
        [TickFlag.ESTOP] * 3
        + [TickFlag.WATCHDOG] * 2
        + [TickFlag.UWB_STOP | TickFlag.STALE_UWB] * 4
        + [TickFlag.NONFINITE_COMMAND]
        + [TickFlag.LEADER_FAR] * 2
        + [TickFlag.ESTOP | TickFlag.ACCEL_LIMIT]
        + [TickFlag.ACCEL_LIMIT] * 5
        + [TickFlag.SPEED_LIMIT] * 5
        + [TickFlag.ACCEL_LIMIT | TickFlag.SPEED_LIMIT] * 2
        + [TickFlag.STALE_UWB | TickFlag.HOLDING, TickFlag.INTERVENTION, TickFlag.NO_COMMAND]
        + [TickFlag.NONE] * 7
    )
    arrays = straight_run(len(flags), 1.0)
    arrays.flags[:] = [int(f) for f in flags]
    series = run_series(arrays)

    assert run_metrics(series).safety_stop_ticks == 3 + 2 + 4 + 1 + 2 + 1
    np.testing.assert_array_equal(series.safety_stop, [bool(f & SAFETY_STOP_FLAGS) for f in flags])
    assert SAFETY_STOP_FLAGS == (
        TickFlag.ESTOP
        | TickFlag.WATCHDOG
        | TickFlag.UWB_STOP
        | TickFlag.NONFINITE_COMMAND
        | TickFlag.LEADER_FAR
    )


@pytest.mark.parametrize(
    ("mask", "expected"),
    [
        ([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], 3),
        ([1, 1, 0, 0, 1], 2),
        ([1, 1, 1, 1, 1], 1),
        ([0, 0, 0, 0, 0], 0),
        ([1, 0, 1, 0, 1], 3),
    ],
)
def test_interventions_count_separate_stretches(mask: list[int], expected: int) -> None:
    arrays = straight_run(len(mask), 1.0)
    arrays.intervention[:] = np.asarray(mask, dtype=bool)
    metrics = run_metrics(arrays)
    assert metrics.interventions == expected


# -- without ground truth: the radios and the applied command ------------------------------------------


def test_without_ground_truth_the_geometry_comes_from_the_radios() -> None:
    rows = 100
    arrays = grid(rows)
    set_uwb(arrays, slice(None), 0, MOUNT_1, 3.0, 0.0)
    set_uwb(arrays, slice(None), 1, MOUNT_2, 3.0, 0.0)
    arrays.applied[:, 0] = 0.8
    arrays.applied[:, 1] = 0.1
    series = run_series(arrays)
    metrics = run_metrics(series)

    r1, r2 = float(arrays.ranges[0, 0]), float(arrays.ranges[0, 1])
    assert r1 == pytest.approx(math.hypot(2.65, 0.25)) and r2 == pytest.approx(r1)
    assert metrics.geometry_source == "uwb" and metrics.motion_source == "applied"
    assert metrics.distance_mean_m == pytest.approx((r1 + r2) / 2)
    assert metrics.angle_mae_deg == pytest.approx(0.0, abs=1e-9)
    assert metrics.speed_mean == pytest.approx(0.8)
    assert metrics.yaw_rate_mean == pytest.approx(0.1)
    assert metrics.accel_rms == pytest.approx(0.0) and metrics.yaw_accel_rms == pytest.approx(0.0)
    assert np.isnan(series.accel_mps2[0]) and np.isfinite(series.speed_mps).all()
    assert metrics.out_of_view_s == 0.0
    assert np.isnan(series.leader_xy).all() and np.isnan(series.chair_xy).all()


def test_uwb_bearing_is_that_of_the_fused_point_and_distance_the_mean_range() -> None:
    rows = 40
    arrays = grid(rows)
    set_uwb(arrays, slice(None), 0, MOUNT_1, 3.0, 1.0)
    set_uwb(arrays, slice(None), 1, MOUNT_2, 3.0, 1.0)
    metrics = run_metrics(arrays)

    expected_distance = (math.hypot(2.65, 0.75) + math.hypot(2.65, 1.25)) / 2
    assert metrics.distance_mean_m == pytest.approx(expected_distance)
    assert metrics.distance_mean_m != pytest.approx(math.hypot(3.0, 1.0))  # carries the radios' offset
    assert metrics.angle_mae_deg == pytest.approx(math.degrees(math.atan2(1.0, 3.0)))


def test_uwb_with_one_radio_or_none() -> None:
    rows = 30
    arrays = grid(rows)
    set_uwb(arrays, slice(0, 10), 0, MOUNT_1, 2.0, -0.5)
    set_uwb(arrays, slice(0, 10), 1, MOUNT_2, 2.0, -0.5)
    set_uwb(arrays, slice(10, 20), 0, MOUNT_1, 2.0, -0.5)  # radio 2 silent
    arrays.ranges[20:, 1] = 2.0  # radio 2 ranges without an angle; radio 1 silent
    arrays.range_valid[20:, 1] = True
    arrays.uwb_age[20:, 1] = 0.01
    arrays.aoas[20:, 1] = 0.3  # not valid: ignored
    series = run_series(arrays)

    np.testing.assert_allclose(series.distance_m[10:20], math.hypot(1.65, -0.75))
    np.testing.assert_allclose(series.angle_offset_deg[:20], math.degrees(math.atan2(-0.5, 2.0)))
    np.testing.assert_allclose(series.distance_m[20:], 2.0)
    assert np.isnan(series.angle_offset_deg[20:]).all()
    np.testing.assert_array_equal(series.out_of_view, np.arange(rows) >= 20)
    assert run_metrics(series).out_of_view_s == pytest.approx(10 * DT)


def test_uwb_geometry_uses_the_recorded_mounts() -> None:
    rows = 20
    mounts = [(0.5, 0.4, 0.2), (0.5, -0.4, -0.2)]
    arrays = grid(rows)
    arrays.metadata["radio_mounts"] = json.dumps([{"x": x, "y": y, "yaw": yaw} for x, y, yaw in mounts])
    for radio, (mx, my, yaw) in enumerate(mounts):
        set_uwb(arrays, slice(None), radio, (mx, my), 4.0, 0.0)
        arrays.aoas[:, radio] -= yaw  # the angle in the radio's own (turned) frame
    metrics = run_metrics(arrays)

    assert metrics.angle_mae_deg == pytest.approx(0.0, abs=1e-9)
    assert metrics.distance_mean_m == pytest.approx(math.hypot(3.5, 0.4))


# -- aggregate -------------------------------------------------------------------------------------------


def _metrics(**changes: object) -> RunMetrics:
    base = run_metrics(straight_run(50, 1.0), target_distance_m=2.0)
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def test_aggregate_takes_minimum_maxima_sums_and_means() -> None:
    a = _metrics(
        ticks=100,
        duration_s=2.0,
        min_distance_m=1.2,
        max_distance_m=3.0,
        angle_max_deg=20.0,
        distance_mean_m=2.0,
        speed_mean=1.0,
        accel_rms=0.2,
        out_of_view_s=0.5,
        safety_stop_ticks=3,
        interventions=1,
        jerk_rms=math.nan,
        yaw_jerk_rms=math.nan,
    )
    b = _metrics(
        ticks=50,
        duration_s=1.0,
        min_distance_m=0.9,
        max_distance_m=4.0,
        angle_max_deg=10.0,
        distance_mean_m=2.4,
        speed_mean=0.6,
        accel_rms=0.4,
        out_of_view_s=0.25,
        safety_stop_ticks=2,
        interventions=4,
        jerk_rms=3.0,
        yaw_jerk_rms=math.nan,
    )
    out = aggregate([a, b])

    assert out["runs"] == 2
    assert out["min_distance_m"] == pytest.approx(0.9)
    assert out["max_distance_m"] == pytest.approx(4.0)
    assert out["angle_max_deg"] == pytest.approx(20.0)
    assert out["ticks"] == 150 and out["safety_stop_ticks"] == 5 and out["interventions"] == 5
    assert out["duration_s"] == pytest.approx(3.0) and out["out_of_view_s"] == pytest.approx(0.75)
    assert out["distance_mean_m"] == pytest.approx(2.2)
    assert out["speed_mean"] == pytest.approx(0.8)
    assert out["accel_rms"] == pytest.approx(0.3)
    assert out["jerk_rms"] == pytest.approx(3.0)  # the mean of the runs that have it
    assert out["yaw_jerk_rms"] is None
    assert out["target_distance_m"] == pytest.approx(2.0)
    assert out["geometry_source"] == "ground_truth" and out["motion_source"] == "ground_truth"
    json.dumps(out, allow_nan=False)


def test_aggregate_marks_mixed_sources_and_one_run_is_itself() -> None:
    a = _metrics()
    b = _metrics(geometry_source="uwb", motion_source="applied")
    assert aggregate([a, b])["geometry_source"] == "mixed"
    assert aggregate([a, b])["motion_source"] == "mixed"

    single = aggregate([a])
    for key, value in a.as_dict().items():
        assert single[key] == (pytest.approx(value) if isinstance(value, float) else value)


def test_aggregate_of_nothing_is_an_error() -> None:
    with pytest.raises(ValueError, match="at least one run"):
        aggregate([])


# -- edge cases ------------------------------------------------------------------------------------------


def test_an_empty_session_has_no_figures() -> None:
    metrics = run_metrics(grid(0))
    assert metrics.ticks == 0 and metrics.duration_s == 0.0
    assert math.isnan(metrics.distance_mean_m) and metrics.interventions == 0
    assert metrics.as_dict()["distance_mean_m"] is None


def test_a_single_tick_has_geometry_but_no_motion() -> None:
    metrics = run_metrics(straight_run(1, 1.0))
    assert metrics.ticks == 1 and metrics.duration_s == pytest.approx(DT)
    assert metrics.distance_mean_m == pytest.approx(math.sqrt(5.0))
    assert math.isnan(metrics.speed_mean) and math.isnan(metrics.accel_rms)


# -- end to end ------------------------------------------------------------------------------------------


def test_a_recorded_simulated_session_agrees_with_the_simulators_summary(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    result = run_simulation(SimulateConfig(out=out, scenario="line", controller="expert", duration_s=8.0))
    arrays = read_session(out)
    metrics = run_metrics(arrays)

    assert metrics.geometry_source == "ground_truth" and metrics.motion_source == "ground_truth"
    assert metrics.ticks == result.ticks == len(arrays)
    assert metrics.duration_s == pytest.approx(result.simulated_s)
    assert abs(metrics.distance_mean_m - result.distance_mean_m) < 0.2
    assert metrics.min_distance_m == pytest.approx(result.distance_min_m, abs=0.2)
    assert metrics.max_distance_m == pytest.approx(result.distance_max_m, abs=0.2)
    assert metrics.speed_mean == pytest.approx(result.speed_mean_mps, abs=0.1)
    assert metrics.safety_stop_ticks == 0 and metrics.interventions == 0
    assert math.isfinite(metrics.accel_rms) and math.isfinite(metrics.jerk_rms)


def test_uwb_readings_held_past_their_freshness_do_not_count() -> None:
    """A radio that stopped reporting keeps its last (valid) reading, ageing: it says nothing about now."""
    rows = 40
    arrays = grid(rows)
    set_uwb(arrays, slice(0, rows), 0, MOUNT_1, 2.0, 0.0)
    set_uwb(arrays, slice(0, rows), 1, MOUNT_2, 2.0, 0.0)
    arrays.uwb_age[20:, :] = np.linspace(0.2, 1.0, 20)[:, None]  # both radios silent from row 20
    series = run_series(arrays)
    assert np.isfinite(series.distance_m[:20]).all()
    assert np.isnan(series.distance_m[20:]).all()
    assert not series.out_of_view[:20].any()
    assert series.out_of_view[20:].all()
