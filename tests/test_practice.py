"""Practice recoveries: the DART disturbance on a live chair, before the safety layer, opt-in.

The loop's rules with exact ports on the simulated clock (what is disturbed, what never is, what the
safety layer bounds), the simulated chair's path and the recorded session, and the live runtime with
its real viser UI: the checkbox switches it, the status panel and the teleop state show it.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from app.core.clock import SimulatedClock
from app.core.disturbance import DisturbanceConfig, OrnsteinUhlenbeck
from app.core.practice import PracticeRecoveries
from app.core.runtime import LiveConfig, LiveRuntime
from app.core.safety import SafetyConfig, SafetyLayer
from app.core.server import core_status
from app.sim.disturbance import DisturbedBase
from app.ui.status import practice_rows
from recorder.model import STOP, TICK_PERIOD_S, Command, EventKind, Mode, TickFlag
from recorder.reader import read_session
from tests.live_helpers import live_chair, wait_until, ws_url
from tests.test_live_server import _drive, _welcome, connect
from tests.test_loop import Constant, Operator, kinds, make_loop, run_ticks


def test_the_chair_is_told_the_command_plus_the_drift_and_the_operators_command_is_recorded() -> None:
    wanted = Command(0.6, 0.1)
    loop, base = make_loop(human=Operator(wanted))
    loop.request_practice(True)
    ticks = run_ticks(loop, 500)
    assert loop.practice.enabled
    on = [e for e in ticks[0].events if e.kind is EventKind.PRACTICE_ON]
    assert len(on) == 1 and json.loads(on[0].detail) == {
        "speed_std_mps": 0.15,
        "yaw_rate_std_rps": 0.15,
        "correlation_time_s": 0.6,
    }
    assert all(t.human == wanted for t in ticks), "the recorded human command is the operator's own"
    settled = ticks[100:]
    dv = np.array([t.applied.v - wanted.v for t in settled])
    dw = np.array([t.applied.omega - wanted.omega for t in settled])
    assert (np.abs(dv) > 1e-3).mean() > 0.9 and (np.abs(dw) > 1e-3).mean() > 0.9
    assert 0.05 < dv.std() < 0.3 and 0.05 < dw.std() < 0.3
    assert base.applied[: len(ticks)] == [t.applied for t in ticks], "applied is what the chair was told"


def test_off_by_default_and_off_again_on_request() -> None:
    wanted = Command(0.5, 0.0)
    loop, _ = make_loop(human=Operator(wanted))
    ticks = run_ticks(loop, 100)
    assert not loop.practice.enabled and ticks[-1].applied == wanted
    loop.request_practice(True)
    run_ticks(loop, 200)
    loop.request_practice(False)
    loop.request_practice(False)  # a repeat changes nothing and records nothing
    ticks = run_ticks(loop, 100)
    assert kinds(ticks).count(EventKind.PRACTICE_OFF) == 1 and ticks[0].events[0].detail == ""
    assert ticks[-1].applied == wanted, "off: the command goes through as it came (after the ramp)"


def test_the_safety_layer_bounds_it_speed_acceleration_and_direction() -> None:
    cfg = SafetyConfig()
    # At the limits: every disturbance outward is clipped, and the output moves within the ramps.
    loop, _ = make_loop(human=Operator(Command(cfg.v_max, cfg.omega_max)), safety=SafetyLayer(cfg))
    loop.request_practice(True)
    ticks = run_ticks(loop, 3000)
    v = np.array([t.applied.v for t in ticks])
    w = np.array([t.applied.omega for t in ticks])
    assert v.max() <= cfg.v_max and np.abs(w).max() <= cfg.omega_max
    assert sum(bool(t.flags & TickFlag.SPEED_LIMIT) for t in ticks) > 500
    assert (v[500:] < cfg.v_max - 0.05).any(), "the drift pulls back from the limit too"
    dv, dw = np.diff(v), np.diff(w)
    assert dv.max() <= cfg.accel_max * TICK_PERIOD_S + 1e-9
    assert dv.min() >= -cfg.decel_max * TICK_PERIOD_S - 1e-9
    assert np.abs(dw).max() <= cfg.alpha_max * TICK_PERIOD_S + 1e-9
    # Creeping forward: the drift may stop the chair, never send it backwards.
    loop, _ = make_loop(human=Operator(Command(0.05, 0.0)))
    loop.request_practice(True)
    ticks = run_ticks(loop, 3000)
    assert min(t.applied.v for t in ticks) >= 0.0
    assert any(t.applied.v == 0.0 for t in ticks[100:]) and any(t.applied.v > 0.1 for t in ticks)
    # Turning on the spot stays on the spot.
    loop, _ = make_loop(human=Operator(Command(0.0, 0.5)))
    loop.request_practice(True)
    ticks = run_ticks(loop, 500)
    assert all(t.applied.v == 0.0 for t in ticks) and len({t.applied.omega for t in ticks[100:]}) > 100


def test_holding_still_or_letting_go_is_an_exact_stop() -> None:
    loop, base = make_loop(human=Operator(STOP))
    loop.request_practice(True)
    ticks = run_ticks(loop, 300)
    assert all(t.applied == STOP for t in ticks) and all(c == STOP for c in base.applied)
    # Driving, then silence: the watchdog's stop is a clean zero, every tick after it.
    loop, _ = make_loop(human=Operator(Command(0.6, 0.2), silent_after_s=3.0))
    loop.request_practice(True)
    ticks = run_ticks(loop, 300)
    assert ticks[140].applied != Command(0.6, 0.2)
    stopped = [t for t in ticks if t.index * TICK_PERIOD_S > 3.0 + 0.25 + TICK_PERIOD_S]
    assert stopped and all(t.applied == STOP and t.flags & TickFlag.WATCHDOG for t in stopped)
    # Nobody at all.
    loop, _ = make_loop()
    loop.request_practice(True)
    assert all(t.applied == STOP for t in run_ticks(loop, 100))


def test_never_while_a_controller_drives_nor_during_a_takeover() -> None:
    operator = Operator(STOP)
    loop, _ = make_loop(human=operator, policy=Constant(Command(0.8, 0.0)), mode=Mode.AUTONOMOUS)
    loop.request_practice(True)
    ticks = run_ticks(loop, 200)
    assert loop.practice.enabled and ticks[-1].applied == Command(0.8, 0.0)
    assert all(t.applied == Command(0.8, 0.0) for t in ticks[60:])
    operator.command = Command(0.4, 0.5)  # a takeover: the intervention is the operator's, undisturbed
    ticks = run_ticks(loop, 200)
    assert all(t.intervention for t in ticks) and all(t.applied == Command(0.4, 0.5) for t in ticks[100:])
    loop, _ = make_loop(human=Operator(STOP), baseline=Constant(Command(0.7, 0.1)), mode=Mode.BASELINE)
    loop.request_practice(True)
    assert all(t.applied == Command(0.7, 0.1) for t in run_ticks(loop, 200)[60:])


def test_shadow_is_disturbed_like_manual() -> None:
    loop, _ = make_loop(
        human=Operator(Command(0.5, 0.0)), policy=Constant(Command(1.0, 0.0)), mode=Mode.SHADOW
    )
    loop.request_practice(True)
    ticks = run_ticks(loop, 300)
    assert all(t.controller == Command(1.0, 0.0) and t.human == Command(0.5, 0.0) for t in ticks)
    assert sum(t.applied != Command(0.5, 0.0) for t in ticks[100:]) > 190


def test_the_estop_stops_a_practising_chair_at_once() -> None:
    loop, _ = make_loop(human=Operator(Command(0.8, 0.3)))
    loop.request_practice(True)
    run_ticks(loop, 200)
    worker = threading.Thread(target=loop.estop, args=("ui",))
    worker.start()
    worker.join()
    ticks = run_ticks(loop, 100)
    assert all(t.applied == STOP and t.flags & TickFlag.ESTOP for t in ticks)
    loop.reset_estop()
    assert run_ticks(loop, 100)[-1].applied != Command(0.8, 0.3), "after the reset it practises again"


def test_the_same_seed_drifts_the_same_and_the_simulators_process_is_this_one() -> None:
    def drive(seed: int) -> list[Command]:
        practice = PracticeRecoveries(DisturbanceConfig(), np.random.default_rng(seed))
        loop, _ = make_loop(human=Operator(Command(0.5, 0.1)), practice=practice)
        loop.request_practice(True)
        return [t.applied for t in run_ticks(loop, 300)]

    assert drive(1) == drive(1) and drive(1) != drive(2)

    class Sink:
        def __init__(self) -> None:
            self.got: list[Command] = []

        def apply(self, command: Command, now_s: float) -> None:
            self.got.append(command)

        def close(self) -> None:
            pass

    sink = Sink()
    wrapped = DisturbedBase(sink, DisturbanceConfig(), np.random.default_rng(5))
    process = OrnsteinUhlenbeck(DisturbanceConfig(), np.random.default_rng(5))
    for k in range(200):
        wrapped.apply(Command(0.5, 0.0), k * TICK_PERIOD_S)
        process.advance(k * TICK_PERIOD_S)
        assert sink.got[-1] == Command(0.5 + process.speed, process.yaw_rate)


def _simulated_run(tmp_path: Path, practice: bool) -> Path:
    """15 s of the simulated operator following the leader on a simulated clock, recorded."""
    config = LiveConfig(
        sessions=tmp_path / ("on" if practice else "off"),
        scenario="square",
        operator="simulated",
        practice=practice,
    )
    runtime = LiveRuntime(config, clock=SimulatedClock())
    path = runtime.recording.start("practice" if practice else "plain")
    runtime.loop.run(max_ticks=750)
    if practice:
        runtime.set_practice(False)
        runtime.loop.run(max_ticks=50)
    session = runtime.recording.stop()
    assert session is not None and session.path == path and not session.error
    runtime.close()
    return path


def test_a_practice_session_records_the_operators_command_its_events_and_a_different_path(
    tmp_path: Path,
) -> None:
    plain = read_session(_simulated_run(tmp_path, practice=False))
    drifted = read_session(_simulated_run(tmp_path, practice=True))
    assert "practice" not in plain.metadata
    assert json.loads(drifted.metadata["practice"])["correlation_time_s"] == 0.6
    events = [(e.kind, e.detail) for e in drifted.events if e.kind.value.startswith("practice")]
    assert [k for k, _ in events] == [EventKind.PRACTICE_ON, EventKind.PRACTICE_OFF]
    assert json.loads(events[0][1])["speed_std_mps"] == 0.15
    assert not [e for e in plain.events if e.kind.value.startswith("practice")]
    # The plain run applies what the operator asked for (ramped); the practice run told the chair more.
    driving = drifted.human_valid & (np.abs(drifted.human[:, 0]) > 0.1)
    gap = np.abs(drifted.applied - drifted.human)[driving]
    assert (gap.max(axis=1) > 0.02).mean() > 0.5
    plain_driving = plain.human_valid & (np.abs(plain.human[:, 0]) > 0.1)
    assert (np.abs(plain.applied - plain.human)[plain_driving].max(axis=1) > 0.02).mean() < 0.2
    assert (drifted.applied[:, 0] <= SafetyConfig().v_max).all()
    # The chair's path differs, and the operator kept following (the leader stayed near).
    n = min(len(plain.t), len(drifted.t)) - 60
    apart = np.hypot(*(plain.chair_pose[:n, :2] - drifted.chair_pose[:n, :2]).T)
    assert apart.max() > 0.1
    distance = np.hypot(*(drifted.leader_pose[:n, :2] - drifted.chair_pose[:n, :2]).T)
    assert distance[250:].max() < 4.0


def test_followme_demo_and_run_take_practice(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from app.cli import followme as cli
    from app.cli import live as cli_live

    seen: list[LiveConfig] = []

    class StopError(Exception):
        pass

    def refuse(config: LiveConfig, record: str | None = None) -> None:
        seen.append(config)
        raise StopError

    monkeypatch.setattr("app.core.process.spawn_core", refuse)
    monkeypatch.chdir(tmp_path)
    for argv in (["demo", "--practice"], ["run", "--practice", "--base", "none"], ["demo"]):
        args: argparse.Namespace = cli._build_parser().parse_args(argv)
        with pytest.raises(StopError):
            cli_live.cmd_live(args)
    assert [c.practice for c in seen] == [True, True, False]


def _status_has_practice(text: str) -> bool:
    return "**Practice recoveries** on" in text


@pytest.mark.slow
def test_the_checkbox_switches_it_on_the_live_runtime(tmp_path: Path) -> None:
    with live_chair(tmp_path) as ui:
        runtime = ui.runtime
        box = ui.recording.practice
        assert box.value is False and not runtime.practice_enabled and not ui.teleop_state()["practice"]
        box.value = True  # type: ignore[misc]  # what a click does: the callback asks the runtime
        assert wait_until(lambda: runtime.practice_enabled)
        assert wait_until(lambda: _status_has_practice(ui.status.text.content))
        assert ui.teleop_state()["practice"] is True
        path = runtime.recording.start("practice-ui")
        with connect(ws_url(ui)) as ws:
            _welcome(ws)
            seq = _drive(ws, 0, 1.5, 0.6, 0.0)
            box.value = False  # type: ignore[misc]
            assert wait_until(lambda: not runtime.practice_enabled)
            ws.send(json.dumps({"type": "cmd", "seq": seq + 1, "v": 0, "omega": 0, "deadman": False}))
            time.sleep(0.1)
        assert wait_until(lambda: not _status_has_practice(ui.status.text.content))
        session = runtime.recording.stop()
    assert session is not None and session.path == path
    arrays = read_session(path)
    assert json.loads(arrays.metadata["practice"])["speed_std_mps"] == 0.15
    driving = arrays.human_valid & np.isclose(arrays.human[:, 0], 0.6)
    assert driving.sum() > 40
    assert (np.abs(arrays.applied[driving, 1]) > 1e-3).mean() > 0.5, "the chair was told to drift"
    assert (arrays.human[driving, 1] == 0.0).all(), "the recorded command is what the operator sent"
    assert [e.kind for e in arrays.events if e.kind is EventKind.PRACTICE_OFF] == [EventKind.PRACTICE_OFF]


def test_the_status_row_says_on_and_why_it_rests(tmp_path: Path) -> None:
    runtime = LiveRuntime(
        LiveConfig(sessions=tmp_path, scenario="line", practice=True), clock=SimulatedClock()
    )
    assert practice_rows(core_status(runtime)) == []  # asked for; on from the first tick
    runtime.loop.run(max_ticks=3)
    assert practice_rows(core_status(runtime))[0].startswith(
        "**Practice recoveries** on (±0.15 m/s, ±0.15 rad/s): drift now"
    )
    runtime.estop("test")
    assert practice_rows(core_status(runtime))[0].endswith("paused (e-stop)")
    runtime.close()
