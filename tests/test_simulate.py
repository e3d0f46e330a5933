"""A simulated session end to end: the real loop, safety layer and recorder over the simulator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from app.simulate import SimulateConfig, run_simulation
from recorder.model import Mode
from recorder.reader import read_session


def test_a_long_random_session_keeps_the_leader_walking(tmp_path: Path):
    out = tmp_path / "long.mcap"
    result = run_simulation(SimulateConfig(out=out, scenario="random", duration_s=300.0, seed=3))
    arrays = read_session(out)
    assert len(arrays) == result.ticks == 15_000
    leader_step = np.hypot(*np.diff(arrays.leader_pose[:, :2], axis=0).T)
    last_minute = leader_step[-3000:].sum()
    assert last_minute > 20.0, "the random scenario covers the whole requested duration"
    assert (arrays.mode == int(Mode.MANUAL)).all() and arrays.human_valid.all()


def test_expert_sessions_are_demonstrations_with_their_configuration(tmp_path: Path):
    out = tmp_path / "eight.mcap"
    result = run_simulation(SimulateConfig(out=out, scenario="eight", seed=2, notes="dry run"))
    arrays = read_session(out)
    assert result.distance_min_m > 0.5
    assert 1.4 < result.distance_mean_m < 2.3
    meta = arrays.metadata
    assert meta["scenario"] == "eight" and meta["seed"] == "2" and meta["operator_notes"] == "dry run"
    mounts = json.loads(meta["radio_mounts"])
    assert [m["y"] for m in mounts] == [0.25, -0.25]
    np.testing.assert_array_equal(arrays.human, arrays.applied)  # the safety layer let every command through
