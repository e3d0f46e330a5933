"""``followme emulate`` and ``followme run --config`` as a user runs them: real processes, real ports."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from app.devices.config import load_hardware_config
from tests.test_cli import followme, one_json_object


def test_emulate_prints_its_ports_and_a_config_and_run_drives_from_it(tmp_path: Path) -> None:
    emulator = subprocess.Popen(
        [sys.executable, "-m", "followme", "emulate", "--device", "dwm1001", "--device", "base", "--pty",
         "--dir", str(tmp_path), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert emulator.stdout is not None
        ports = one_json_object(emulator.stdout.readline())
        assert ports["format"] == "dwm1001" and ports["base"] == str(tmp_path / "base")
        config = load_hardware_config(ports["config"])
        assert [r.port for r in config.radios] == ports["radios"] and config.base is not None
        assert all(Path(p).resolve().as_posix().startswith("/dev/pts/") for p in ports["radios"])
        sessions = str(tmp_path / "s")
        args = ("run", "--config", ports["config"], "--port", "0", "--duration", "3", "--sessions", sessions)
        run = followme(*args, timeout=60)
        assert run.returncode == 0, run.stderr
        assert "followme UI: http://127.0.0.1:" in run.stdout
    finally:
        emulator.send_signal(signal.SIGTERM)
        out, _ = emulator.communicate(timeout=20)
    assert emulator.returncode == 0 and out == ""
    assert not (tmp_path / "uwb1").exists()  # unplugged on the way out


def test_run_with_a_bad_hardware_file_exits_2_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "chair.toml"
    bad.write_text("[radios.1]\nformat = 'nlink'\n")
    done = followme("run", "--config", str(bad), "--port", "0", "--duration", "1")
    assert done.returncode == 2 and str(bad) in done.stderr and "two radio tables" in done.stderr
    missing = followme("run", "--config", str(tmp_path / "none.toml"), "--port", "0")
    assert missing.returncode == 2 and "no such file" in missing.stderr
    only = followme("emulate", "--device", "nlink", "--device", "qorvo", "--pty", "--json")
    assert only.returncode == 2 and "one radio format" in one_json_object(only.stdout)["error"]
