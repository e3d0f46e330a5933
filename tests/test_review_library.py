"""The session library: real sessions, a truncated one and a file that is not MCAP, listed, never a crash."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.core.clock import SimulatedClock
from app.core.runtime import LiveConfig, LiveRuntime
from app.review.library import list_entry, scan_library
from app.simulate import SimulateConfig, run_simulation
from tests.conftest import write_crashed


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("library")
    run_simulation(
        SimulateConfig(out=root / "sim-line.mcap", scenario="line", controller="expert", duration_s=6)
    )
    runtime = LiveRuntime(LiveConfig(sessions=root, scenario="line"), clock=SimulatedClock())
    runtime.loop.run(max_ticks=20)
    runtime.recording.start("walk by the lake", "grass, wet")
    runtime.loop.run(max_ticks=150)
    runtime.estop("test")
    runtime.loop.run(max_ticks=25)
    runtime.reset_estop()
    runtime.loop.run(max_ticks=25)
    live = runtime.recording.stop()
    assert live is not None
    write_crashed(root / "sim-line.mcap", root / "crashed.mcap")  # no footer, written minutes ago
    (root / "notes.mcap").write_text("not a recording\n")
    (root / "other.txt").write_text("ignored: not .mcap")
    return root


def test_the_library_lists_every_mcap_good_first_bad_with_the_reason(folder: Path) -> None:
    entries = scan_library([folder])
    assert [Path(e.path).name for e in entries][:2] == ["sim-line.mcap", next(folder.glob("walk*")).name]
    by_name = {Path(e.path).name: e for e in entries}
    assert len(entries) == 4 and "other.txt" not in by_name
    crashed, text = by_name["crashed.mcap"], by_name["notes.mcap"]
    assert crashed.status == "truncated" and crashed.recoverable and "footer" in crashed.reason
    assert text.status == "not-mcap" and not text.recoverable and text.reason
    assert [e.ok for e in entries] == [True, True, False, False]


def test_an_entry_carries_what_the_summary_and_metadata_say(folder: Path) -> None:
    sim = list_entry(folder / "sim-line.mcap")
    assert sim.ok and sim.ticks == 300 and sim.duration_s == pytest.approx(5.98, abs=0.03)
    assert sim.modes == {"manual": 1.0} and sim.intervention_ticks == 0 and sim.source == "simulator"
    (live_path,) = folder.glob("walk*")
    live = list_entry(live_path)
    assert live.name == "walk by the lake" and live.notes == "grass, wet"
    assert live.ticks == 200 and live.start is not None and live.start.endswith("+00:00")
    assert live.events.get("estop") == 1 and live.events.get("estop_reset") == 1
    assert live.as_dict()["events"] == live.events


def test_a_missing_file_is_an_entry_too(tmp_path: Path) -> None:
    entry = list_entry(tmp_path / "gone.mcap")
    assert entry.status == "unreadable" and "gone.mcap" in entry.reason


def test_a_file_without_its_end_written_seconds_ago_is_a_recording_not_a_crash(
    folder: Path, tmp_path: Path
) -> None:
    live = write_crashed(folder / "sim-line.mcap", tmp_path / "now.mcap", age_s=1.0)
    entry = list_entry(live)
    assert entry.status == "recording" and not entry.recoverable and "being recorded" in entry.reason
