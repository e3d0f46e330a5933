"""The file is a plain ROS 2 MCAP bag: rosbags and mcap read it with nothing but what is in the file."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Nodetype
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from recorder.decode import decode_columns, fixed_layout
from recorder.model import Tick
from recorder.reader import read_session, read_summary
from recorder.schemas import (
    EVENT,
    MSG_DEFINITIONS,
    TICK_STATE,
    TOPICS,
    TWIST_STAMPED,
    UWB_MEASUREMENT,
    TickEncoder,
    schema_text,
    typestore,
)
from recorder.synthetic import synthetic_ticks

WriteSession = Callable[..., tuple[Path, list[Tick]]]


def test_profile_and_encodings(write_session: WriteSession) -> None:
    path, _ = write_session(50)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            assert schema.data.decode() == schema_text(schema.name)


def test_rosbags_reads_every_message_with_the_files_own_schemas(write_session: WriteSession) -> None:
    path, _ = write_session(600)
    store = get_typestore(Stores.EMPTY)  # nothing known in advance: every type comes from the file
    count = 0
    with Reader(path) as reader:
        for connection in reader.connections:
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        assert {c.topic: c.msgtype for c in reader.connections} == {t.name: t.msgtype for t in TOPICS}
        for connection, timestamp, raw in reader.messages():
            msg: Any = store.deserialize_cdr(raw, connection.msgtype)
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == timestamp
            count += 1
    assert count == read_summary(path).message_count > 600 * 4


def test_anyreader_decodes_the_values_we_wrote(write_session: WriteSession) -> None:
    path, ticks = write_session(300)
    by_stamp = {t.stamp_ns: t for t in ticks}
    seen = 0
    with AnyReader([path]) as reader:
        for connection, timestamp, raw in reader.messages():
            msg: Any = reader.deserialize(raw, connection.msgtype)
            tick = by_stamp[timestamp]
            if connection.topic == "/followme/tick":
                assert (msg.index, msg.mode, msg.flags) == (tick.index, int(tick.mode), int(tick.flags))
                seen += 1
            elif connection.topic == "/uwb/2":
                reading = tick.observation.radios[1]
                assert msg.radio == 2 and msg.header.frame_id == "uwb_2"
                assert msg.range_valid == reading.range_valid
                assert msg.range == reading.range_m or (math.isnan(msg.range) and math.isnan(reading.range_m))
            elif connection.topic == "/cmd_vel/applied":
                assert (msg.twist.linear.x, msg.twist.angular.z) == (tick.applied.v, tick.applied.omega)
                assert msg.header.frame_id == "base_link"
            elif connection.topic == "/ground_truth/leader":
                assert tick.truth is not None and msg.header.frame_id == "world"
                assert msg.pose.position.x == tick.truth.leader.x
                q = msg.pose.orientation
                assert 2 * math.atan2(q.z, q.w) == pytest.approx(tick.truth.leader.yaw, abs=1e-12)
            elif connection.topic == "/followme/events":
                assert msg.kind in {e.kind.value for e in tick.events}
    assert seen == len(ticks)


def test_own_type_definitions_match_the_brief() -> None:
    store = typestore()
    fields = {name: [f for f, _ in store.fielddefs[name][1]] for name in MSG_DEFINITIONS}
    assert fields[UWB_MEASUREMENT] == [
        "header",
        "radio",
        "range",
        "aoa",
        "range_valid",
        "aoa_valid",
        "age",
        "received",
    ]
    assert fields[TICK_STATE] == [
        "header",
        "index",
        "mode",
        "flags",
        "intervention",
        "human_valid",
        "human_age",
        "controller_valid",
        "lateness",
    ]
    assert fields[EVENT] == ["header", "kind", "detail"]
    assert "MSG: std_msgs/Header" in schema_text(UWB_MEASUREMENT)


def test_numpy_decoding_equals_rosbags_on_a_real_file(write_session: WriteSession) -> None:
    """The fast path must be bit-for-bit what rosbags' deserialize_cdr gives, on every topic and field."""
    path, _ = write_session(1200)
    store = typestore()
    raw: dict[str, list[bytes]] = {}
    types: dict[str, str] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None
            raw.setdefault(channel.topic, []).append(message.data)
            types[channel.topic] = schema.name
    for topic, datas in raw.items():
        msgtype = types[topic]
        wanted = {path: path for path in _primitive_paths(store, msgtype)}
        if not wanted:
            continue
        if topic != "/followme/events":
            assert fixed_layout(store, msgtype, datas[0]) is not None, topic
        fast = decode_columns(store, msgtype, datas, wanted)
        slow = decode_columns(store, msgtype, datas, wanted, use_numpy=False)
        for column in wanted:
            same = fast[column].astype(slow[column].dtype)
            np.testing.assert_array_equal(same, slow[column], err_msg=column)


def test_messages_that_break_the_fixed_layout_fall_back_to_rosbags() -> None:
    store = typestore()
    ticks = list(synthetic_ticks(20))
    encoder = TickEncoder()
    datas = [dict(encoder.encode(t))["/cmd_vel/applied"] for t in ticks]
    other: Any = store.deserialize_cdr(datas[0], TWIST_STAMPED)
    other.header.frame_id = "odom"  # same type, another frame: a different size
    datas.append(bytes(store.serialize_cdr(other, TWIST_STAMPED)))
    wanted = {"v": "twist.linear.x"}
    fast = decode_columns(store, TWIST_STAMPED, datas, wanted)
    slow = decode_columns(store, TWIST_STAMPED, datas, wanted, use_numpy=False)
    np.testing.assert_array_equal(fast["v"], slow["v"])
    assert fixed_layout(store, EVENT, dict(encoder.encode(ticks[0]))["/followme/events"]) is not None
    assert decode_columns(store, EVENT, [], {"kind": "kind"})["kind"].shape == (0,)


def test_read_session_uses_the_fast_path_and_agrees(write_session: WriteSession) -> None:
    path, ticks = write_session(500)
    arrays = read_session(path)
    assert arrays.ranges.shape == (500, 2)
    assert [int(i) for i in arrays.index] == [t.index for t in ticks]


def _primitive_paths(store: object, msgtype: str, prefix: str = "") -> list[str]:
    out: list[str] = []
    for name, (kind, arg) in store.fielddefs[msgtype][1]:  # type: ignore[attr-defined]
        if kind == Nodetype.NAME:
            out += _primitive_paths(store, arg, f"{prefix}{name}.")
        elif kind == Nodetype.BASE and arg[0] != "string":
            out.append(f"{prefix}{name}")
    return out
