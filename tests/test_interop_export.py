"""Datasets out, each read back with the matching reader: LeRobot-style parquet with pyarrow, rosbag2
with rosbags, CSV with the csv module."""

from __future__ import annotations

import csv
import json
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


def test_lerobot_dataset_reads_back_with_pyarrow(sessions: list[Path], tmp_path: Path) -> None:
    report = export(sessions, "lerobot", tmp_path / "ds")
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    lengths = [len(read_session(p)) for p in sessions]
    assert info["fps"] == 50 and info["total_episodes"] == 2 and info["total_frames"] == sum(lengths)
    assert info["features"]["observation.state"]["names"] == ["r1", "a1", "r2", "a2"]
    episodes = [
        json.loads(line) for line in (tmp_path / "ds" / "meta" / "episodes.jsonl").read_text().splitlines()
    ]
    assert [e["length"] for e in episodes] == lengths
    first = pq.read_table(
        tmp_path / "ds" / info["data_path"].format(episode_chunk=0, episode_index=0)
    ).to_pydict()
    second = pq.read_table(tmp_path / "ds" / "data" / "chunk-000" / "episode_000001.parquet").to_pydict()
    arrays = read_session(sessions[0])
    state = np.array(first["observation.state"])
    valid = np.array(first["observation.state_valid"])
    assert state.shape == (lengths[0], 4) and np.array(first["action"]).shape == (lengths[0], 2)
    row = int(np.flatnonzero(valid.all(axis=1))[50])
    assert state[row] == pytest.approx(
        [arrays.ranges[row, 0], arrays.aoas[row, 0], arrays.ranges[row, 1], arrays.aoas[row, 1]], abs=1e-5
    )
    assert first["action"][row] == pytest.approx(arrays.human[row], abs=1e-6)  # the demonstrated command
    assert first["episode_index"][0] == 0 and second["episode_index"][0] == 1
    assert second["index"][0] == lengths[0]  # a global frame index across episodes
    assert first["next.done"][-1] and not first["next.done"][0]
    # is_pair is the trainer's own rule, review labels included: the same pairs followme trains on.
    assert sum(first["is_pair"]) == load_session(sessions[0], DatasetConfig()).report.pairs
    assert not any(first["is_pair"][100:150])
    assert report.frames == sum(lengths)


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
    frames = pq.read_table(tmp_path / "r" / "data" / "chunk-000" / "episode_000000.parquet").to_pydict()
    assert sum(frames["is_pair"]) == load_session(sessions[0], DatasetConfig(inputs="R")).report.pairs
    stats = json.loads((tmp_path / "r" / "meta" / "stats.json").read_text())
    assert len(stats["observation.state"]["mean"]) == 4 and all(
        v is not None for v in stats["action"]["mean"]
    )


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
