"""DART-style perturbed demonstrations: the chair executes the command plus a disturbance, never on a stop."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.sim.disturbance import DisturbanceConfig, DisturbedBase
from app.sim.seeding import Stream, stream_rng
from app.simulate import SimulateConfig, run_simulation
from recorder.model import STOP, Command
from recorder.reader import read_session


class RecordingBase:
    def __init__(self) -> None:
        self.applied: list[Command] = []
        self.closed = False

    def apply(self, command: Command, now_s: float) -> None:
        self.applied.append(command)

    def close(self) -> None:
        self.closed = True


def _drive(config: DisturbanceConfig, commands: list[Command], seed: int = 0) -> list[Command]:
    inner = RecordingBase()
    base = DisturbedBase(inner, config, stream_rng(seed, Stream.DISTURBANCE))
    for k, command in enumerate(commands):
        base.apply(command, k * 0.02)
    base.close()
    assert inner.closed
    return inner.applied


def test_the_disturbance_has_the_configured_spread_and_pace() -> None:
    config = DisturbanceConfig(speed_std_mps=0.15, yaw_rate_std_rps=0.1, correlation_time_s=0.6)
    executed = _drive(config, [Command(0.8, 0.2)] * 50_000)
    dv = np.array([c.v - 0.8 for c in executed[500:]])
    dw = np.array([c.omega - 0.2 for c in executed[500:]])
    assert dv.std() == pytest.approx(0.15, rel=0.1)
    assert dw.std() == pytest.approx(0.1, rel=0.1)
    assert abs(dv.mean()) < 0.02
    lag = round(0.6 / 0.02)  # one correlation time: autocorrelation e^-1
    corr = float(np.corrcoef(dv[:-lag], dv[lag:])[0, 1])
    assert corr == pytest.approx(math.exp(-1.0), abs=0.08)


def test_a_stop_is_never_disturbed() -> None:
    executed = _drive(DisturbanceConfig(), [Command(0.5, 0.0)] * 100 + [STOP] * 100)
    assert all(c == STOP for c in executed[100:])
    assert any(c.v != 0.5 for c in executed[:100])


def test_the_same_seed_gives_the_same_disturbance() -> None:
    commands = [Command(0.5, 0.1)] * 200
    assert _drive(DisturbanceConfig(), commands, 3) == _drive(DisturbanceConfig(), commands, 3)
    assert _drive(DisturbanceConfig(), commands, 3) != _drive(DisturbanceConfig(), commands, 4)


def test_bad_configs_are_refused() -> None:
    with pytest.raises(ValueError, match="speed_std_mps"):
        DisturbanceConfig(speed_std_mps=-1.0)
    with pytest.raises(ValueError, match="correlation_time_s"):
        DisturbanceConfig(correlation_time_s=0.0)


def test_a_perturbed_demonstration_records_the_demonstrators_command(tmp_path: Path) -> None:
    """The human command is the demonstrator's own; the chair's true motion carries the disturbance."""
    clean = tmp_path / "clean.mcap"
    perturbed = tmp_path / "perturbed.mcap"
    run_simulation(SimulateConfig(out=clean, scenario="line", controller="expert", duration_s=15.0))
    run_simulation(
        SimulateConfig(
            out=perturbed,
            scenario="line",
            controller="expert",
            duration_s=15.0,
            disturbance=DisturbanceConfig(),
        )
    )
    a, b = read_session(clean), read_session(perturbed)
    assert "disturbance" not in a.metadata
    assert json.loads(b.metadata["disturbance"])["speed_std_mps"] == DisturbanceConfig().speed_std_mps
    np.testing.assert_array_equal(b.human, b.applied)  # recorded: what was decided, not the disturbance
    # The chair's path differs (it was disturbed) and the demonstrator corrected it: still following.
    lateral = np.abs(b.chair_pose[:, 1])
    assert lateral.max() > np.abs(a.chair_pose[:, 1]).max() + 0.02
    distance = np.hypot(*(b.leader_pose[:, :2] - b.chair_pose[:, :2]).T)
    assert 1.0 < distance[-300:].mean() < 2.5
