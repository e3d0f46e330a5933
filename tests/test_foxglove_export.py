"""Sessions that open ready in Foxglove: the copy with the scene (``--format foxglove``), read back with
the mcap library and decoded by the schemas it holds, and the shipped layout checked against real
messages."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from app.interop.foxglove_export import COPY_RECORD, write_foxglove_copy
from app.interop.foxglove_scene import OFFSET_TOPIC, SCENE_TOPIC, TRANSFORMS_TOPIC
from app.simulate import SimulateConfig, run_simulation
from recorder.reader import read_session
from recorder.schemas import TOPIC_BY_NAME, typestore
from tests.conftest import write_crashed
from tests.foxglove_client import protobuf_class
from tests.test_cli import followme, one_json_object

LAYOUT = Path(__file__).parent.parent / "docs" / "foxglove" / "followme-layout.json"


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fox") / "walk.mcap"
    run_simulation(SimulateConfig(out=out, scenario="square", controller="expert", duration_s=20, seed=3))
    return out


@pytest.fixture(scope="module")
def copy(session: Path) -> Path:
    target = session.with_suffix(".foxglove.mcap")
    written = write_foxglove_copy(session, read_session(session, strict=True), target)
    assert written == 500  # 20 s at 25 Hz
    return target


def _messages(path: Path) -> list[tuple[str, str, str, bytes, int, int, bytes]]:
    """``(topic, schema name, schema encoding, schema data, log time, sequence, data)`` of each."""
    with path.open("rb") as stream:
        return [
            (c.topic, s.name, s.encoding, s.data, m.log_time, m.sequence, m.data)
            for s, c, m in make_reader(stream).iter_messages(log_time_order=True)
            if s is not None
        ]


def test_the_copy_holds_every_record_of_the_session_and_the_scene(session: Path, copy: Path) -> None:
    original = _messages(session)
    copied = _messages(copy)
    added = {SCENE_TOPIC, TRANSFORMS_TOPIC, OFFSET_TOPIC}
    assert [m for m in copied if m[0] not in added] == original  # byte for byte, in order
    with session.open("rb") as a, copy.open("rb") as b:
        before = [(r.name, r.metadata) for r in make_reader(a).iter_metadata()]
        after = [(r.name, r.metadata) for r in make_reader(b).iter_metadata()]
    assert after[: len(before)] == before and after[-1][0] == COPY_RECORD
    assert after[-1][1]["scene_hz"] == "25"
    arrays, again = read_session(session), read_session(copy)  # followme still reads the copy
    assert len(again) == len(arrays)
    assert (again.ranges[again.range_valid] == arrays.ranges[arrays.range_valid]).all()
    scenes = [m for m in copied if m[0] == SCENE_TOPIC]
    assert len(scenes) == 500 and scenes[0][1:3] == ("foxglove.SceneUpdate", "protobuf")
    decoded = protobuf_class("foxglove.SceneUpdate", scenes[-1][3]).FromString(scenes[-1][6])
    ids = {e.id for e in decoded.entities}
    assert {"chair", "radio_1", "radio_2", "leader_estimate", "leader_truth"} <= ids
    offsets = [json.loads(m[6]) for m in copied if m[0] == OFFSET_TOPIC]
    true = [o["true_distance_m"] for o in offsets if o["true_distance_m"] is not None]
    fused = [o["distance_m"] for o in offsets if o["distance_m"] is not None]
    assert len(true) == 500 and len(fused) > 400
    assert abs(sorted(fused)[len(fused) // 2] - sorted(true)[len(true) // 2]) < 0.6  # same leader


def test_the_layout_names_only_topics_and_fields_that_exist(copy: Path, tmp_path: Path) -> None:
    driven = tmp_path / "baseline.mcap"  # a controller drives: /cmd_vel/controller has messages too
    run_simulation(SimulateConfig(out=driven, scenario="line", controller="baseline", duration_s=3, seed=4))
    driven_copy = tmp_path / "baseline.foxglove.mcap"
    write_foxglove_copy(driven, read_session(driven, strict=True), driven_copy)
    layout = json.loads(LAYOUT.read_text())
    paths = []
    for config in layout["configById"].values():
        paths += [p["value"] for p in config.get("paths", [])]
        if "topicPath" in config:
            paths.append(config["topicPath"])
        for topic in config.get("topics", {}):
            paths.append(topic)
    assert len(paths) >= 20
    samples: dict[str, Any] = {}
    for topic, schema_name, encoding, schema, _, _, data in _messages(copy) + _messages(driven_copy):
        if topic not in samples:
            if encoding == "ros2msg":
                samples[topic] = typestore().deserialize_cdr(data, TOPIC_BY_NAME[topic].msgtype)
            elif encoding == "protobuf":
                samples[topic] = protobuf_class(schema_name, schema).FromString(data)
            else:
                samples[topic] = json.loads(data)
    for message_path in paths:
        topic = max((t for t in samples if message_path == t or message_path.startswith(t + ".")), key=len)
        value = samples[topic]
        for field in filter(None, message_path.removeprefix(topic).split(".")):
            value = value[field] if isinstance(value, dict) else getattr(value, field)
        assert value is not None or topic == OFFSET_TOPIC, message_path
    used = {p.split(".")[0] for p in paths}
    assert {SCENE_TOPIC, "/uwb/1", "/cmd_vel/applied", "/followme/tick", "/followme/events"} <= used
    assert OFFSET_TOPIC in used
    assert set(layout["configById"]) == _panels(layout["layout"])  # every panel placed, none missing


def _panels(node: Any) -> set[str]:
    if isinstance(node, str):
        return {node}
    return _panels(node["first"]) | _panels(node["second"])


def test_the_cli_writes_a_copy_per_session_and_refuses_a_truncated_one(session: Path, tmp_path: Path) -> None:
    done = followme(
        "export", str(session), str(session), "--format", "foxglove", "--out", str(tmp_path / "f"), "--json"
    )
    assert done.returncode == 0, done.stderr
    payload = one_json_object(done.stdout)
    assert payload["sessions"] == 2 and [Path(f).name for f in payload["files"]] == [
        "walk.foxglove.mcap",
        "walk-2.foxglove.mcap",
    ]
    assert all(any(m[0] == SCENE_TOPIC for m in _messages(Path(f))) for f in payload["files"])
    crashed = write_crashed(session, tmp_path / "crashed.mcap", fraction=0.6)
    refused = followme("export", str(crashed), "--format", "foxglove", "--out", str(tmp_path / "g"), "--json")
    assert refused.returncode == 2 and "recover" in one_json_object(refused.stdout)["error"]
    assert not (tmp_path / "g").exists() or not any((tmp_path / "g").iterdir())  # nothing half-written
