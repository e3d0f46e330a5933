"""Per-topic column buffers, and their alignment onto the tick rows of a ``SessionArrays``.

``read_session`` feeds each topic's raw messages into a :class:`TopicBuffer`; every few thousand
messages the buffer decodes them in bulk (``recorder.decode``) into growing numpy columns, so memory
stays bounded by the decoded arrays, never a list of every raw message. :func:`assemble` then places
each topic's values on the row of the tick whose stamp equals the message's log time: a writer that
follows the format gives every message of a tick that tick's stamp, so an exact ``searchsorted``
match is the alignment, no tolerance or nearest-neighbour guess involved.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from recorder.arrays import SessionArrays, empty_arrays
from recorder.decode import decode_columns
from recorder.model import Event, EventKind
from recorder.schemas import (
    APPLIED_TOPIC,
    CHAIR_TOPIC,
    CONTROLLER_TOPIC,
    EVENT,
    EVENTS_TOPIC,
    HUMAN_TOPIC,
    LEADER_TOPIC,
    POSE_STAMPED,
    TICK_STATE,
    TICK_TOPIC,
    TWIST_STAMPED,
    UWB_MEASUREMENT,
    UWB_TOPICS,
    typestore,
)

BATCH_MESSAGES = 16_384
"""Raw messages held before a bulk decode: bounds memory to a few MB whatever the session's length."""

_TWIST = {"v": "twist.linear.x", "omega": "twist.angular.z"}
_POSE = {
    "x": "pose.position.x",
    "y": "pose.position.y",
    "qx": "pose.orientation.x",
    "qy": "pose.orientation.y",
    "qz": "pose.orientation.z",
    "qw": "pose.orientation.w",
}
_UWB = {
    "range": "range",
    "aoa": "aoa",
    "range_valid": "range_valid",
    "aoa_valid": "aoa_valid",
    "age": "age",
    "sec": "received.sec",
    "nanosec": "received.nanosec",
}
_TICK = {
    "index": "index",
    "mode": "mode",
    "flags": "flags",
    "intervention": "intervention",
    "human_valid": "human_valid",
    "human_age": "human_age",
    "controller_valid": "controller_valid",
    "lateness": "lateness",
}
COLUMNS: dict[str, tuple[str, dict[str, str]]] = {
    TICK_TOPIC: (TICK_STATE, _TICK),
    UWB_TOPICS[0]: (UWB_MEASUREMENT, _UWB),
    UWB_TOPICS[1]: (UWB_MEASUREMENT, _UWB),
    HUMAN_TOPIC: (TWIST_STAMPED, _TWIST),
    CONTROLLER_TOPIC: (TWIST_STAMPED, _TWIST),
    APPLIED_TOPIC: (TWIST_STAMPED, _TWIST),
    LEADER_TOPIC: (POSE_STAMPED, _POSE),
    CHAIR_TOPIC: (POSE_STAMPED, _POSE),
    EVENTS_TOPIC: (EVENT, {"kind": "kind", "detail": "detail"}),
}


class _Growing:
    """A 1-D array that grows by doubling; starts at the expected size so one allocation is typical."""

    def __init__(self, capacity: int) -> None:
        self._data: npt.NDArray[Any] | None = None
        self._capacity = max(capacity, 16)
        self._size = 0

    def extend(self, values: npt.NDArray[Any]) -> None:
        if self._data is None:
            self._data = np.empty(max(self._capacity, len(values)), dtype=values.dtype)
        needed = self._size + len(values)
        if needed > len(self._data):
            grown = np.empty(max(needed, 2 * len(self._data)), dtype=self._data.dtype)
            grown[: self._size] = self._data[: self._size]
            self._data = grown
        self._data[self._size : needed] = values
        self._size = needed

    def values(self, dtype: Any) -> npt.NDArray[Any]:
        if self._data is None:
            return np.empty(0, dtype=dtype)
        return self._data[: self._size]


class TopicBuffer:
    """One topic's messages: raw ones waiting for a bulk decode, decoded columns, log times."""

    def __init__(self, msgtype: str, columns: dict[str, str], expected: int) -> None:
        self.msgtype = msgtype
        self.columns = columns
        self.times: list[int] = []
        self.datas: list[bytes] = []
        self.log_times = _Growing(expected)
        self.decoded = {name: _Growing(expected) for name in columns}

    def flush(self) -> None:
        if not self.datas:
            return
        values = decode_columns(typestore(), self.msgtype, self.datas, self.columns)
        for name, array in values.items():
            self.decoded[name].extend(array)
        self.log_times.extend(np.array(self.times, dtype=np.int64))
        self.times, self.datas = [], []

    def column(self, name: str) -> npt.NDArray[Any]:
        return self.decoded[name].values(np.float64)


def assemble(path: str, buffers: dict[str, TopicBuffer]) -> SessionArrays:
    tick = buffers.get(TICK_TOPIC)
    stamps = tick.log_times.values(np.int64) if tick is not None else np.empty(0, np.int64)
    order = np.argsort(stamps, kind="stable")
    stamps = stamps[order]
    out = empty_arrays(path, len(stamps))
    out.stamp_ns = stamps
    out.t = (stamps - stamps[0]) / 1e9 if len(stamps) else np.zeros(0)
    if tick is not None:
        out.index = tick.column("index")[order].astype(np.int64)
        out.mode = tick.column("mode")[order].astype(np.int8)
        out.flags = tick.column("flags")[order].astype(np.uint32)
        out.intervention = tick.column("intervention")[order].astype(bool)
        out.human_valid = tick.column("human_valid")[order].astype(bool)
        out.human_age = tick.column("human_age")[order].astype(np.float64)
        out.controller_valid = tick.column("controller_valid")[order].astype(bool)
        out.lateness = tick.column("lateness")[order].astype(np.float64)

    def rows(topic: str) -> tuple[TopicBuffer, npt.NDArray[np.intp], npt.NDArray[np.bool_]] | None:
        buffer = buffers.get(topic)
        if buffer is None:
            return None
        times = buffer.log_times.values(np.int64)
        where = np.minimum(np.searchsorted(stamps, times), max(len(stamps) - 1, 0))
        hit = stamps[where] == times if len(stamps) else np.zeros(len(times), bool)
        if not hit.all():
            out.dropped[topic] = int((~hit).sum())
        return buffer, where[hit], hit

    for radio, topic in enumerate(UWB_TOPICS):
        if (found := rows(topic)) is not None:
            buffer, at, hit = found
            out.ranges[at, radio] = buffer.column("range")[hit]
            out.aoas[at, radio] = buffer.column("aoa")[hit]
            out.range_valid[at, radio] = buffer.column("range_valid")[hit] != 0
            out.aoa_valid[at, radio] = buffer.column("aoa_valid")[hit] != 0
            out.uwb_age[at, radio] = buffer.column("age")[hit]
            sec = buffer.column("sec")[hit].astype(np.int64)
            out.uwb_received_ns[at, radio] = sec * 1_000_000_000 + buffer.column("nanosec")[hit].astype(
                np.int64
            )
    for topic, target in (
        (HUMAN_TOPIC, out.human),
        (CONTROLLER_TOPIC, out.controller),
        (APPLIED_TOPIC, out.applied),
    ):
        if (found := rows(topic)) is not None:
            buffer, at, hit = found
            target[at, 0] = buffer.column("v")[hit]
            target[at, 1] = buffer.column("omega")[hit]
    present = []
    for topic, target in ((LEADER_TOPIC, out.leader_pose), (CHAIR_TOPIC, out.chair_pose)):
        mask = np.zeros(len(stamps), bool)
        if (found := rows(topic)) is not None:
            buffer, at, hit = found
            target[at, 0] = buffer.column("x")[hit]
            target[at, 1] = buffer.column("y")[hit]
            target[at, 2] = quaternion_yaw(*(buffer.column(c)[hit] for c in ("qx", "qy", "qz", "qw")))
            mask[at] = True
        present.append(mask)
    out.truth_valid = present[0] & present[1]
    _events(out, buffers.get(EVENTS_TOPIC), stamps)
    return out


def _events(out: SessionArrays, buffer: TopicBuffer | None, stamps: npt.NDArray[np.int64]) -> None:
    if buffer is None:
        return
    times = buffer.log_times.values(np.int64)
    order = np.argsort(times, kind="stable")
    kinds, details = buffer.column("kind"), buffer.column("detail")
    known = {k.value: k for k in EventKind}
    for i in order:
        kind, detail = str(kinds[i]), str(details[i])
        if kind in known:
            out.events.append(Event(known[kind], detail, int(times[i])))
        else:  # written by a newer version: keep it readable rather than failing
            out.events.append(Event(EventKind.NOTE, f"[{kind}] {detail}", int(times[i])))
    times = times[order]
    where = np.minimum(np.searchsorted(stamps, times), max(len(stamps) - 1, 0))
    hit = stamps[where] == times if len(stamps) else np.zeros(len(times), bool)
    out.event_rows = np.where(hit, where, -1).astype(np.int64)


def quaternion_yaw(
    qx: npt.NDArray[np.float64],
    qy: npt.NDArray[np.float64],
    qz: npt.NDArray[np.float64],
    qw: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """Yaw (rotation about z, in (-π, π]) of unit quaternions; NaN in, NaN out."""
    yaw: npt.NDArray[np.float64] = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return yaw


__all__ = ["BATCH_MESSAGES", "COLUMNS", "TopicBuffer", "assemble", "quaternion_yaw"]
