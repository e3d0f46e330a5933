"""Datasets out, each read back with the matching reader: LeRobot v3.0 parquet with pyarrow (LeRobot
itself reads it in tests/test_lerobot_load.py), rosbag2 with rosbags, CSV with the csv module."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from app.interop.export import export
from app.simulate import SimulateConfig, run_simulation
from recorder.labels import Segment, SessionLabels, save_labels
from recorder.reader import read_session, read_summary
from tests.conftest import write_crashed
from tests.test_cli import followme, one_json_object
from trainer.dataset import DatasetConfig, load_session


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("export")
    paths = []
    for k, scenario in enumerate(("line", "eight")):
        path = root / f"{scenario}.mcap"
        run_simulation(SimulateConfig(out=path, scenario=scenario, controller="expert", duration_s=8, seed=k))
        paths.append(path)
    stamps = read_session(paths[0]).stamp_ns
    save_labels(
        paths[0], SessionLabels(paths[0].name).add(Segment("exclude", int(stamps[100]), int(stamps[149])))
    )
    return paths


def _frames(root: Path) -> dict[str, list[Any]]:
    """Every data file's frames, in LeRobot's order (its ``data/*/*.parquet`` glob, sorted)."""
    import pyarrow as pa

    files = sorted((root / "data").glob("*/*.parquet"))
    frames: dict[str, list[Any]] = pa.concat_tables([pq.read_table(f) for f in files]).to_pydict()
    return frames


def _episodes(root: Path) -> list[dict[str, Any]]:
    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    return [row for f in files for row in pq.read_table(f).to_pylist()]


def test_lerobot_dataset_reads_back_with_pyarrow(sessions: list[Path], tmp_path: Path) -> None:
    report = export(sessions, "lerobot", tmp_path / "ds")
    root = tmp_path / "ds"
    info = json.loads((root / "meta" / "info.json").read_text())
    lengths = [len(read_session(p)) for p in sessions]
    assert info["codebase_version"] == "v3.0" and info["fps"] == 50 and info["video_path"] is None
    assert info["total_episodes"] == 2 and info["total_frames"] == sum(lengths) == report.frames
    assert info["splits"] == {"train": "0:2"} and info["chunks_size"] == 1000
    assert info["features"]["observation.state"]["names"] == ["r1", "a1", "r2", "a2"]
    assert info["features"]["mode"]["codes"] == {
        "0": "manual",
        "1": "shadow",
        "2": "autonomous",
        "3": "baseline",
    }
    assert sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()) == [
        "data/chunk-000/file-000.parquet",  # both episodes in one data file
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
    ]
    tasks = pq.read_table(root / "meta" / "tasks.parquet")
    assert tasks.to_pydict() == {"task_index": [0], "task": ["follow the walking leader"]}
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]  # pandas' index
    episodes = _episodes(root)
    assert [e["length"] for e in episodes] == lengths and episodes[1]["dataset_from_index"] == lengths[0]
    assert [e["followme/source_file"] for e in episodes] == [str(p) for p in sessions]
    assert episodes[0]["followme/excluded_ticks"] == 50 and episodes[0]["tasks"] == [
        "follow the walking leader"
    ]
    frames = _frames(root)
    assert set(frames) == set(info["features"])  # the columns are the features, no more
    arrays = read_session(sessions[0])
    state = np.array(frames["observation.state"][: lengths[0]])
    valid = np.array(frames["observation.state_valid"][: lengths[0]])
    row = int(np.flatnonzero(valid.all(axis=1))[50])
    assert state[row] == pytest.approx(
        [arrays.ranges[row, 0], arrays.aoas[row, 0], arrays.ranges[row, 1], arrays.aoas[row, 1]], abs=1e-5
    )
    assert frames["action"][row] == pytest.approx(arrays.human[row], abs=1e-6)  # the demonstrated command
    assert frames["episode_index"][lengths[0]] == 1 and frames["index"] == list(range(sum(lengths)))
    assert frames["next.done"][lengths[0] - 1] and not frames["next.done"][0]
    # is_pair is the trainer's own rule, review labels included: the same pairs followme trains on.
    pairs = frames["is_pair"][: lengths[0]]
    assert sum(pairs) == load_session(sessions[0], DatasetConfig()).report.pairs and not any(pairs[100:150])
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert set(stats["action"]) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    action = np.array(frames["action"], dtype=np.float64)
    assert stats["action"]["mean"] == pytest.approx(action.mean(axis=0), abs=1e-6)  # pooled = direct
    assert stats["action"]["std"] == pytest.approx(action.std(axis=0), abs=1e-6)
    assert stats["action"]["count"] == [sum(lengths)] and stats["index"]["max"] == [sum(lengths) - 1]
    policy = np.array(frames["policy_v"], dtype=np.float64)  # the expert drove: no policy ran
    assert np.isnan(policy).all() and "policy_v" not in stats


def test_the_lerobot_frames_carry_the_csv_columns(sessions: list[Path], tmp_path: Path) -> None:
    """Item 4: every CSV column is a LeRobot feature of the same name and the same values (NaN where
    the CSV has an empty cell; mode and flags as their integer codes)."""
    from app.review.columns import MODE_CODES
    from app.review.export import CSV_COLUMNS

    export(sessions[:1], "lerobot", tmp_path / "ds")
    export(sessions[:1], "csv", tmp_path / "csv")
    frames = _frames(tmp_path / "ds")
    with open(tmp_path / "csv" / "line.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert tuple(rows[0]) == CSV_COLUMNS and set(CSV_COLUMNS) <= set(frames)
    assert "index" not in CSV_COLUMNS and [int(r["tick_index"]) for r in rows] == frames["tick_index"]
    names = {v: k for k, v in MODE_CODES.items()}
    for name in CSV_COLUMNS:
        cells = [r[name] for r in rows]
        stored = frames[name]
        if name == "mode":
            assert [names[c] for c in cells] == stored
        elif name == "flags":
            assert all((c == "") == (v == 0) for c, v in zip(cells, stored, strict=True))
        elif name in ("stamp_ns", "tick_index"):
            assert [int(c) for c in cells] == stored
        else:
            expected = [math.nan if c == "" else float(c) for c in cells]
            assert np.array(stored, dtype=np.float64) == pytest.approx(expected, abs=1e-3, nan_ok=True), name


def test_the_session_format_documents_every_column() -> None:
    """docs/session-format.md's column table is the one definition, row for row."""
    from app.review.columns import TICK_COLUMNS

    text = (Path(__file__).resolve().parents[1] / "docs" / "session-format.md").read_text()
    table = text.split("<!-- tick-columns -->")[1]
    rows = [
        [cell.strip().strip("`") for cell in line.strip().strip("|").split("|")]
        for line in table.splitlines()
        if line.startswith("| `")
    ]
    documented = [tuple(r[:5]) for r in rows]
    assert documented == [(c.name, c.unit, c.dtype, c.topic, c.field) for c in TICK_COLUMNS]


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_append_continues_the_dataset_and_skips_what_it_holds(sessions: list[Path], tmp_path: Path) -> None:
    root = tmp_path / "ds"
    export(sessions[:1], "lerobot", root)
    copy = tmp_path / "copy.mcap"
    copy.write_bytes(sessions[0].read_bytes())
    done = followme(
        "export", str(sessions[1]), str(copy), "--format", "lerobot", "--out", str(root), "--append", "--json"
    )
    assert done.returncode == 0, done.stderr
    payload = one_json_object(done.stdout)
    assert payload["sessions"] == 1 and payload["total_episodes"] == 2
    assert payload["skipped"] == [{"session": str(copy), "reason": "already in the dataset (the same file)"}]
    lengths = [len(read_session(p)) for p in sessions]
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2 and info["total_frames"] == sum(lengths)
    assert (root / "data" / "chunk-000" / "file-001.parquet").is_file()  # a new data file, as LeRobot resumes
    episodes = _episodes(root)
    assert [(e["meta/episodes/file_index"], e["data/file_index"]) for e in episodes] == [(0, 0), (1, 1)]
    frames = _frames(root)
    assert frames["index"] == list(range(sum(lengths))) and frames["episode_index"][-1] == 1
    stats = json.loads((root / "meta" / "stats.json").read_text())
    action = np.array(frames["action"], dtype=np.float64)  # re-aggregated over both episodes
    assert stats["action"]["mean"] == pytest.approx(action.mean(axis=0), abs=1e-6)
    before = _snapshot(root)
    again = followme("export", str(sessions[1]), "--format", "lerobot", "--out", str(root), "--append")
    assert again.returncode == 0 and "skipped" in again.stdout and _snapshot(root) == before


def test_append_refuses_what_is_not_its_dataset_and_a_failure_changes_nothing(
    sessions: list[Path], tmp_path: Path
) -> None:
    root = tmp_path / "ds"
    export(sessions[:1], "lerobot", root)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    info = json.loads((root / "meta" / "info.json").read_text())
    other_version = tmp_path / "v21"
    (other_version / "meta").mkdir(parents=True)
    (other_version / "meta" / "info.json").write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    features = tmp_path / "features"
    (features / "meta").mkdir(parents=True)
    del info["features"]["lateness_ms"]
    (features / "meta" / "info.json").write_text(json.dumps(info))
    cases = [
        (tmp_path / "other", [], "not a LeRobot dataset"),
        (other_version, [], "a LeRobot v2.1 dataset"),
        (features, [], "features differ from this export's: lateness_ms"),
        (root, ["--inputs", "R"], "made with --inputs RA, not R"),
    ]
    for out, extra, message in cases:
        args = ("export", str(sessions[1]), "--format", "lerobot", "--out", str(out), "--append", *extra)
        refused = followme(*args, "--json")
        assert refused.returncode == 2 and message in one_json_object(refused.stdout)["error"], refused.stdout
    before = _snapshot(root)
    (root / "meta" / "stats.json.partial").mkdir()  # the stats cannot be written: after the data files
    with pytest.raises(IsADirectoryError):
        export(sessions[1:], "lerobot", root, append=True)
    (root / "meta" / "stats.json.partial").rmdir()
    assert _snapshot(root) == before  # the new data and episodes files are gone again
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(sessions[1].read_bytes())
    damaged.with_name("damaged.labels.json").write_text("{not json")
    bad = followme("export", str(damaged), "--format", "lerobot", "--out", str(root), "--append", "--json")
    assert bad.returncode == 2 and "labels" in one_json_object(bad.stdout)["error"]
    assert _snapshot(root) == before


def test_append_removes_what_an_interrupted_append_left(sessions: list[Path], tmp_path: Path) -> None:
    """A crash between the commit's renames leaves files that no committed episode refers to."""
    root = tmp_path / "ds"
    export(sessions[:1], "lerobot", root)
    orphan = root / "data" / "chunk-000" / "file-001.parquet"
    orphan.write_bytes((root / "data" / "chunk-000" / "file-000.parquet").read_bytes())
    half = root / "meta" / "episodes" / "chunk-000" / "file-001.parquet.partial"
    half.write_bytes(b"half")
    report = export(sessions[1:], "lerobot", root, append=True)
    assert sorted(report.removed) == sorted([str(orphan), str(half)])
    frames = _frames(root)
    assert frames["index"] == list(range(report.total_frames)) and report.total_episodes == 2


def test_data_files_roll_over_at_the_size_limit(sessions: list[Path], tmp_path: Path) -> None:
    from app.interop.lerobot import write_lerobot
    from app.interop.lerobot_layout import next_file

    report = write_lerobot(sessions, tmp_path / "ds", data_files_size_in_mb=0.01)
    assert [Path(f).name for f in report.files] == ["file-000.parquet", "file-001.parquet"]
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["data_files_size_in_mb"] == 0.01
    assert [e["data/file_index"] for e in _episodes(tmp_path / "ds")] == [0, 1]
    assert next_file(0, 998) == (0, 999) and next_file(0, 999) == (1, 0)  # 1000 files a chunk


def test_rosbag2_directories_read_back_with_rosbags(sessions: list[Path], tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    report = export(sessions, "rosbag2", tmp_path / "bags")
    assert [Path(f).name for f in report.files] == ["line", "eight"]
    summary = read_summary(sessions[0])
    with AnyReader([tmp_path / "bags" / "line"]) as reader:  # the followme types come from the bag itself
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {t.name: t.count for t in summary.topics.values()}  # the empty topics too
        uwb = [c for c in reader.connections if c.topic == "/uwb/1"]
        decoded: list[Any] = [
            reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=uwb)
        ]
        ranges = [m.range for m in decoded]
    arrays = read_session(sessions[0])
    assert ranges[:200] == pytest.approx(
        np.where(arrays.range_valid[:200, 0], arrays.ranges[:200, 0], np.nan).tolist(), nan_ok=True
    )


def test_csv_files_and_the_cli(sessions: list[Path], tmp_path: Path) -> None:
    done = followme(
        "export", *map(str, sessions), "--format", "csv", "--out", str(tmp_path / "csv"), "--json"
    )
    assert done.returncode == 0, done.stderr
    payload = one_json_object(done.stdout)
    assert payload["sessions"] == 2 and len(payload["files"]) == 2
    with open(payload["files"][0]) as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == len(read_session(sessions[0])) and sum(int(r["excluded"]) for r in rows) == 50
    again = followme("export", str(sessions[0]), "--format", "csv", "--out", str(tmp_path / "csv"), "--json")
    assert again.returncode == 2 and "not an empty folder" in one_json_object(again.stdout)["error"]
    missing = followme(
        "export", str(tmp_path / "no.mcap"), "--format", "lerobot", "--out", str(tmp_path / "x"), "--json"
    )
    assert missing.returncode == 2 and "no such session" in one_json_object(missing.stdout)["error"]
    crashed = write_crashed(sessions[1], tmp_path / "crashed.mcap", fraction=0.7)
    refused = followme("export", str(crashed), "--format", "rosbag2", "--out", str(tmp_path / "b"), "--json")
    assert refused.returncode == 2 and "recover" in one_json_object(refused.stdout)["error"]


def test_rosbag2_keeps_the_metadata_and_lerobot_follows_the_input_set(
    sessions: list[Path], tmp_path: Path
) -> None:
    from ruamel.yaml import YAML

    export(sessions[:1], "rosbag2", tmp_path / "bags")
    info = YAML(typ="safe").load((tmp_path / "bags" / "line" / "metadata.yaml").read_text())
    custom = info["rosbag2_bagfile_information"]["custom_data"]
    assert custom["followme.session_name"] == read_session(sessions[0]).metadata["session_name"]
    export(sessions[:1], "lerobot", tmp_path / "r", inputs="R")
    frames = _frames(tmp_path / "r")
    assert sum(frames["is_pair"]) == load_session(sessions[0], DatasetConfig(inputs="R")).report.pairs
    info = json.loads((tmp_path / "r" / "meta" / "info.json").read_text())
    assert info["followme"]["inputs"] == "R"


def test_a_bad_session_stops_the_export_before_anything_is_written(
    sessions: list[Path], tmp_path: Path
) -> None:
    crashed = write_crashed(sessions[1], tmp_path / "crashed.mcap", fraction=0.7)
    with pytest.raises(Exception, match="recover"):
        export([sessions[0], crashed], "rosbag2", tmp_path / "out")
    assert not (tmp_path / "out").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError, match="not an empty folder"):
        export(sessions, "csv", tmp_path / "file")
