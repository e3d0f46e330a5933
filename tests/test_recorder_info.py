"""session_info: the JSON behind ``followme info FILE --json``."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest

from recorder.info import format_info, session_info
from recorder.model import Tick
from recorder.reader import read_summary
from recorder.recover import recover

WriteSession = Callable[..., tuple[Path, list[Tick]]]


def test_info_is_json_and_complete(write_session: WriteSession) -> None:
    path, ticks = write_session(6000, seed=5)
    info = session_info(path)
    assert json.loads(json.dumps(info)) == info
    assert info["path"] == str(path) and info["tick_count"] == 6000
    assert info["duration_s"] == pytest.approx(5999 * 0.02)
    assert info["start"].startswith("2023-11-14T22:13:20") and info["start"].endswith("+00:00")
    assert info["topics"]["/followme/tick"] == {"type": "followme_msgs/msg/TickState", "count": 6000}
    assert info["topics"]["/uwb/1"]["type"] == "followme_msgs/msg/UwbMeasurement"
    counts = Counter(t.mode.name.lower() for t in ticks)
    assert {k: v for k, v in info["mode_ticks"].items() if v} == dict(counts)
    assert sum(info["modes"].values()) == pytest.approx(1.0)
    assert info["metadata"]["session_name"] == "s.mcap" and info["metadata"]["format_version"] == "1"


def test_modes_without_stats_are_counted_from_ticks(write_session: WriteSession, tmp_path: Path) -> None:
    path, ticks = write_session(3000, seed=5)
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])  # the stats record is written at close: it is gone
    recover(cut, tmp_path / "rec.mcap")
    info = session_info(tmp_path / "rec.mcap")
    n = info["tick_count"]
    assert 0 < n < 3000
    counts = Counter(t.mode.name.lower() for t in ticks[:n])
    assert {k: v for k, v in info["mode_ticks"].items() if v} == dict(counts)
    records = [name for name, _ in read_summary(tmp_path / "rec.mcap").metadata_records]
    assert "followme.stats" not in records and "followme.recovery" in records


def test_text_forms_for_the_cli(write_session: WriteSession, tmp_path: Path) -> None:
    path, _ = write_session(2000, chunk_size=16 * 1024)
    text = format_info(session_info(path))
    assert str(path) in text and "2000 ticks" in text and "/followme/tick" in text and "scenario" in text
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    report = recover(cut, tmp_path / "rec.mcap")
    as_json = json.loads(json.dumps(report.as_dict()))
    assert as_json["ticks_recovered"] == report.ticks and as_json["complete"] is False
    assert as_json["messages_recovered"]["/followme/tick"] == report.ticks
    assert f"recovered {report.ticks} ticks" in report.describe() and "ends early" in report.describe()
