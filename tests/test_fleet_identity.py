"""Chair identity in sessions, and the recorder's lock that tells a session being recorded."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.core.runtime import LiveConfig, LiveRuntime
from app.devices.config import HardwareConfigError, load_hardware_config
from app.simulate import SimulateConfig, run_simulation
from recorder.reader import read_summary
from recorder.writer import SessionWriter, being_recorded

HARDWARE = """
chair_id = "{chair}"
[radios.1]
format = "nlink"
port = "/dev/ttyUSB0"
x = 0.35
y = 0.25
[radios.2]
format = "nlink"
port = "/dev/ttyUSB1"
x = 0.35
y = -0.25
"""


def test_sessions_carry_the_chair_id(tmp_path: Path) -> None:
    out = tmp_path / "sim.mcap"
    run_simulation(SimulateConfig(out=out, scenario="line", controller="expert", duration_s=1, seed=0))
    assert read_summary(out).metadata["chair_id"] == "sim"
    assert LiveRuntime(LiveConfig(sessions=tmp_path)).session_metadata()["chair_id"] == "sim"
    named = LiveRuntime(LiveConfig(sessions=tmp_path, chair_id="ward-3.chair_2"))
    assert named.session_metadata()["chair_id"] == "ward-3.chair_2"
    with pytest.raises(ValueError, match="--chair-id"):
        LiveConfig(chair_id="no spaces/slashes")


def test_the_hardware_file_names_its_chair(tmp_path: Path) -> None:
    good = tmp_path / "chair.toml"
    good.write_text(HARDWARE.format(chair="clinic-a-07"))
    assert load_hardware_config(good).chair_id == "clinic-a-07"
    bad = tmp_path / "bad.toml"
    bad.write_text(HARDWARE.format(chair="../etc"))
    with pytest.raises(HardwareConfigError, match="chair_id"):
        load_hardware_config(bad)


def test_a_session_is_being_recorded_until_its_writer_closes_or_dies(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    writer = SessionWriter(path, {"session_name": "live"})
    assert being_recorded(path)
    writer.close()
    assert not being_recorded(path) and not being_recorded(tmp_path / "none.mcap")
    script = (
        "import sys, time; from recorder.writer import SessionWriter; "
        "w = SessionWriter(sys.argv[1], {'session_name': 'k'}); print('open', flush=True); time.sleep(60)"
    )
    victim = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", script, str(victim)], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None and child.stdout.readline().strip() == "open"
    assert being_recorded(victim)
    os.kill(child.pid, signal.SIGKILL)
    child.wait(timeout=10)
    deadline = time.monotonic() + 5
    while being_recorded(victim) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not being_recorded(victim)  # the kernel dropped the dead writer's lock: a crashed session
