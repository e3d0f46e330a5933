"""The hand-tuned baseline: proportional on the raw mean range and angle, gains from a config file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from app.core.controllers.base import Controller
from app.core.controllers.baseline import BaselineConfig, BaselineController
from recorder.model import INVALID_READING, STOP, Observation, UwbReading

CFG = BaselineConfig()


def obs(r1: float, a1: float, r2: float, a2: float, age: float = 0.01) -> Observation:
    def reading(r: float, a: float) -> UwbReading:
        return UwbReading(r, a, not math.isnan(r), not math.isnan(a), age)

    return Observation((reading(r1, a1), reading(r2, a2)))


def test_it_is_a_stateless_controller():
    ctrl = BaselineController()
    assert isinstance(ctrl, Controller)
    o = obs(2.5, 0.2, 2.7, 0.1)
    first = ctrl.step(o)
    ctrl.reset()
    assert ctrl.step(o) == first == BaselineController().step(o)


def test_proportional_on_the_mean_range_and_angle_beyond_the_dead_zones():
    cmd = BaselineController().step(obs(2.4, 0.3, 2.6, 0.1))
    assert cmd.v == pytest.approx(
        CFG.distance_gain * (2.5 - CFG.follow_distance_m - CFG.distance_dead_zone_m)
    )
    assert cmd.omega == pytest.approx(CFG.angle_gain * (0.2 - CFG.angle_dead_zone_rad))
    right = BaselineController().step(obs(2.4, -0.3, 2.6, -0.1))
    assert right.omega == pytest.approx(-cmd.omega)


def test_dead_zones_hold_still_and_are_continuous():
    ctrl = BaselineController()
    inside = ctrl.step(obs(1.85, 0.04, 1.85, 0.04))
    assert (inside.v, inside.omega) == (0.0, 0.0)
    edge = CFG.follow_distance_m + CFG.distance_dead_zone_m
    assert ctrl.step(obs(edge + 1e-6, 0.0, edge + 1e-6, 0.0)).v == pytest.approx(0.0, abs=1e-5)


def test_limits():
    ctrl = BaselineController()
    far = ctrl.step(obs(9.0, 1.0, 9.0, 1.0))
    assert far.v == CFG.max_speed_mps and far.omega == CFG.max_yaw_rate_rps
    close = ctrl.step(obs(0.5, -1.0, 0.5, -1.0))
    assert close.v == CFG.min_speed_mps == 0.0 and close.omega == -CFG.max_yaw_rate_rps


def test_stops_when_readings_are_invalid_or_stale():
    ctrl = BaselineController()
    assert ctrl.step(Observation()) == STOP
    assert ctrl.step(obs(3.0, 0.1, 3.0, 0.1, age=0.5)) == STOP


def test_uses_what_is_valid():
    ctrl = BaselineController()
    one = Observation((obs(3.0, 0.3, 0, 0).radios[0], INVALID_READING))
    assert ctrl.step(one) == ctrl.step(obs(3.0, 0.3, 3.0, 0.3))
    ranges_only = ctrl.step(obs(3.0, math.nan, 3.0, math.nan))
    assert ranges_only.v > 0.0 and ranges_only.omega == 0.0


def test_config_round_trips_through_json(tmp_path: Path):
    config = BaselineConfig(distance_gain=0.8, follow_distance_m=2.0)
    path = tmp_path / "baseline.json"
    config.to_json(path)
    assert json.loads(path.read_text())["distance_gain"] == 0.8
    assert BaselineConfig.from_json(path) == config
    assert BaselineConfig.from_dict({"angle_gain": 2.0}).angle_gain == 2.0


def test_config_errors_are_clear(tmp_path: Path):
    with pytest.raises(ValueError, match=r"unknown BaselineConfig field\(s\) gain_k; known: .*distance_gain"):
        BaselineConfig.from_dict({"gain_k": 1.0})
    with pytest.raises(ValueError, match="distance_gain must be a finite number"):
        BaselineConfig(distance_gain=math.nan)
    with pytest.raises(ValueError, match="min_speed_mps"):
        BaselineConfig(min_speed_mps=2.0)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad\.json: not valid JSON"):
        BaselineConfig.from_json(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"bad\.json: expected a JSON object"):
        BaselineConfig.from_json(bad)
    bad.write_text('{"speed": 1}')
    with pytest.raises(ValueError, match=r"bad\.json: unknown BaselineConfig field"):
        BaselineConfig.from_json(bad)
