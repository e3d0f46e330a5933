"""The simulated operator behind ``followme demo --operator simulated``, on the simulated clock.

It drives like the demonstrator when a person would, supervises a policy that drives (takes over
when it errs, hands back after), and always yields to a person holding the deadman in a browser.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.core.clock import SimulatedClock
from app.core.runtime import LiveConfig, LiveRuntime
from recorder.model import Command, EventKind, Mode, Observation
from recorder.reader import read_session


class Spinner:
    """A policy that errs: it turns on the spot whatever it sees."""

    def reset(self) -> None:
        return None

    def step(self, observation: Observation) -> Command:
        return Command(0.0, 0.8)


def _runtime(tmp_path: Path, operator: str = "simulated") -> LiveRuntime:
    config = LiveConfig(sessions=tmp_path, policies=tmp_path / "policies", scenario="line", operator=operator)
    return LiveRuntime(config, clock=SimulatedClock())


def _takeover(runtime: LiveRuntime) -> bool:
    return runtime.loop.arbiter.takeover


def _leader_distance(path: Path) -> np.ndarray:
    arrays = read_session(path)
    rows = arrays.truth_valid
    distance: np.ndarray = np.hypot(*(arrays.leader_pose[rows, :2] - arrays.chair_pose[rows, :2]).T)
    return distance


def test_with_nobody_at_the_keyboard_it_records_a_demonstration(tmp_path: Path) -> None:
    runtime = _runtime(tmp_path)
    path = runtime.recording.start("simulated demonstration")
    runtime.loop.run(max_ticks=1000)  # 20 s
    runtime.recording.stop()
    arrays = read_session(path)
    assert (arrays.mode == Mode.MANUAL).all()
    moving = np.abs(arrays.human[:, 0]) > 0.1
    assert moving.mean() > 0.5, "the demonstrator drives"
    np.testing.assert_allclose(arrays.applied[moving], arrays.human[moving], atol=1e-6)
    assert _leader_distance(path)[-250:].max() < 3.0, "and it follows the leader"
    assert runtime.supervisor is not None and runtime.supervisor.takeovers == 0, "nothing to supervise"


def test_a_browser_operator_holding_the_deadman_comes_first(tmp_path: Path) -> None:
    runtime = _runtime(tmp_path)
    runtime.loop.run(max_ticks=200)
    client = runtime.hub.connect("person")
    assert runtime.hub.command(client.client_id, 0, 0.0, 0.0, deadman=True).accepted
    runtime.loop.run(max_ticks=100)  # the safety layer's deceleration limit ramps the chair down
    tick = runtime.loop.last_tick
    assert tick is not None and tick.human == Command(0.0, 0.0) and tick.applied.v == 0.0
    assert runtime.hub.command(client.client_id, 1, 0.0, 0.0, deadman=False).accepted
    runtime.loop.run(max_ticks=5)
    tick = runtime.loop.last_tick
    assert tick is not None and tick.human is not None and tick.human.v > 0.1, "let go: it drives again"


def test_it_takes_over_from_a_policy_that_errs_and_hands_back(tmp_path: Path) -> None:
    runtime = _runtime(tmp_path)
    runtime.loop.run(max_ticks=300)  # the demonstrator closes up behind the leader
    runtime.loop.set_policy(Spinner(), mode=Mode.AUTONOMOUS)
    path = runtime.recording.start("supervised")
    runtime.loop.run(max_ticks=1500)
    runtime.recording.stop()
    arrays = read_session(path)
    kinds = [e.kind for e in arrays.events]
    assert kinds.count(EventKind.TAKEOVER) >= 2 and kinds.count(EventKind.RESUME) >= 1
    assert runtime.supervisor is not None and runtime.supervisor.takeovers >= 2
    assert 0.2 < arrays.intervention.mean() < 0.95
    # the spinner's prediction is recorded beside every correction; while it drives, the chair turns
    assert np.allclose(arrays.controller[arrays.intervention, 1], 0.8)
    own = ~arrays.intervention & (arrays.mode == Mode.AUTONOMOUS)
    assert np.median(arrays.applied[own, 1]) == pytest.approx(0.8)
    assert _leader_distance(path).min() > 0.5


def test_only_the_simulated_chair_gets_a_simulated_operator(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--base sim"):
        LiveConfig(sessions=tmp_path, base="none", operator="simulated")
    with pytest.raises(ValueError, match="--operator"):
        LiveConfig(sessions=tmp_path, operator="robot")
    runtime = _runtime(tmp_path, operator="browser")
    runtime.loop.run(max_ticks=50)
    tick = runtime.loop.last_tick
    assert runtime.supervisor is None and tick is not None and tick.applied == Command()


def test_a_takeover_a_person_started_waits_for_them_to_resume(tmp_path: Path) -> None:
    runtime = _runtime(tmp_path)
    runtime.loop.run(max_ticks=300)
    runtime.loop.set_policy(Spinner(), mode=Mode.AUTONOMOUS)
    runtime.loop.run(max_ticks=5)
    client = runtime.hub.connect("person")
    assert runtime.hub.command(client.client_id, 0, 0.0, -0.6, deadman=True).accepted
    runtime.loop.run(max_ticks=5)
    assert runtime.loop.arbiter.takeover
    assert runtime.hub.command(client.client_id, 1, 0.0, 0.0, deadman=False).accepted
    takeovers = runtime.supervisor.takeovers if runtime.supervisor else -1
    runtime.loop.run(max_ticks=500)  # 10 s: the leader walks on, the chair waits for the person
    tick = runtime.loop.last_tick
    assert runtime.loop.arbiter.takeover and tick is not None and tick.applied == Command()
    assert runtime.supervisor is not None and runtime.supervisor.takeovers == takeovers
    runtime.loop.request_resume()
    runtime.loop.run(max_ticks=2)
    assert not _takeover(runtime)
    runtime.loop.run(max_ticks=500)
    assert runtime.supervisor.takeovers > takeovers, "the simulated operator supervises again"
