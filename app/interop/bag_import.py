"""ROS bags in: ``followme import BAG --out SESSION.mcap [--map MAP.yaml]``.

Any bag rosbags reads (ROS 1 ``.bag``, ROS 2 sqlite3 or MCAP, through ``rosbags.highlevel.AnyReader``)
becomes a followme session: its range and angle topics become the two radios, a ``Twist`` /
``TwistStamped`` topic the operator's command, two ``PoseStamped`` topics the ground truth of chair
and leader, all resampled onto 50 Hz ticks. A map file says which topic is what (:class:`BagMap`);
without one, :func:`guess_map` picks by type and name and the guess is printed, ready to be saved
and edited.

**Time.** Each message is placed by its header stamp when it has one (the sensor's own time, free of
the recorder's queueing jitter), moved onto the bag's clock by that topic's median difference between
log time and header stamp, because header stamps may come from another clock altogether (the TIERS
fixture's are six weeks before its log times: it was re-recorded from a replay). Messages without a
header use their log time. ``time: log`` uses log times throughout.

**Resampling.** A tick holds each radio's latest measurement at or before it, with its age (the loop's
semantics: a consumer judges freshness by age); poses are interpolated linearly between their
neighbours (mocap runs at 60–120 Hz), ground truth present only between a topic's first and last
message; the command is the latest with its age. Ranges outside a ``Range`` message's
``[min_range, max_range]`` (when those are set) or not finite are invalid.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from recorder.model import TICK_PERIOD_S

F64 = npt.NDArray[np.float64]
RANGE_TYPES = ("sensor_msgs/msg/Range",)
COMMAND_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
POSE_TYPES = ("geometry_msgs/msg/PoseStamped",)


class BagImportError(ValueError):
    """A bag or map that cannot be imported; names the file and the problem."""

    def __init__(self, path: str | os.PathLike[str], cause: str) -> None:
        self.path = os.fspath(path)
        self.cause = cause
        super().__init__(f"{self.path}: {cause}")


@dataclass(frozen=True)
class RadioTopics:
    range: str
    range_field: str = "range"
    aoa: str = ""
    aoa_field: str = "data"
    aoa_unit: str = "rad"
    """``rad`` or ``deg``."""


@dataclass(frozen=True)
class BagMap:
    radios: tuple[RadioTopics | None, RadioTopics | None]
    command: str = ""
    chair_pose: str = ""
    leader_pose: str = ""
    time: str = "header"
    """``header`` (header stamps moved onto the bag's clock) or ``log``."""
    mounts: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.35, 0.25, 0.0),
        (0.35, -0.25, 0.0),
    )

    def topics(self) -> list[str]:
        found = [self.command, self.chair_pose, self.leader_pose]
        for radio in self.radios:
            if radio is not None:
                found += [radio.range, radio.aoa]
        return [t for t in found if t]

    def as_yaml(self) -> str:
        lines = ["radios:"]
        for k, radio in enumerate(self.radios, start=1):
            if radio is None:
                lines.append(f"  {k}: null")
                continue
            lines.append(f"  {k}:")
            lines.append(f"    range: {radio.range}")
            if radio.range_field != "range":
                lines.append(f"    range_field: {radio.range_field}")
            if radio.aoa:
                lines += [
                    f"    aoa: {radio.aoa}",
                    f"    aoa_field: {radio.aoa_field}",
                    f"    aoa_unit: {radio.aoa_unit}",
                ]
        for key in ("command", "chair_pose", "leader_pose"):
            value = getattr(self, key)
            lines.append(f"{key}: {value if value else 'null'}")
        lines.append(f"time: {self.time}")
        lines.append(f"mounts: {[list(m) for m in self.mounts]}")
        return "\n".join(lines) + "\n"


def load_map(path: str | os.PathLike[str]) -> BagMap:
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    name = os.fspath(path)
    try:
        data = YAML(typ="safe").load(Path(name).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BagImportError(name, "no such map file") from None
    except (OSError, YAMLError) as exc:
        raise BagImportError(name, f"not a readable YAML map: {exc}") from None
    if not isinstance(data, dict):
        raise BagImportError(name, "a map is a YAML mapping (radios, command, chair_pose, leader_pose, time)")
    unknown = set(data) - {"radios", "command", "chair_pose", "leader_pose", "time", "mounts"}
    if unknown:
        raise BagImportError(name, f"unknown key(s) {', '.join(sorted(unknown))}")
    radios_data = data.get("radios") or {}
    if not isinstance(radios_data, dict) or not set(radios_data) <= {1, 2, "1", "2"}:
        raise BagImportError(name, "radios: a mapping with keys 1 and/or 2")
    radios: list[RadioTopics | None] = []
    for key in (1, 2):
        item = radios_data.get(key, radios_data.get(str(key)))
        if item is None:
            radios.append(None)
            continue
        if isinstance(item, str):
            item = {"range": item}
        if not isinstance(item, dict) or "range" not in item:
            raise BagImportError(name, f"radios.{key} needs a range topic")
        if item.get("aoa_unit", "rad") not in ("rad", "deg"):
            raise BagImportError(name, f"radios.{key}.aoa_unit must be rad or deg")
        bad = set(item) - {"range", "range_field", "aoa", "aoa_field", "aoa_unit"}
        if bad:
            raise BagImportError(name, f"radios.{key} has unknown key(s) {', '.join(sorted(bad))}")
        radios.append(RadioTopics(**{k: str(v) for k, v in item.items() if v is not None}))
    if radios == [None, None]:
        raise BagImportError(name, "no radio: radios.1 or radios.2 must name a range topic")
    time_source = str(data.get("time", "header"))
    if time_source not in ("header", "log"):
        raise BagImportError(name, f"time must be header or log, got {time_source!r}")
    mounts = data.get("mounts", BagMap.__dataclass_fields__["mounts"].default)
    try:
        first, second = (tuple(float(v) for v in m) for m in mounts)
        if len(first) != 3 or len(second) != 3:
            raise ValueError
    except (TypeError, ValueError):
        raise BagImportError(name, "mounts: two [x, y, yaw] triples") from None
    return BagMap(
        radios=(radios[0], radios[1]),
        command=str(data.get("command") or ""),
        chair_pose=str(data.get("chair_pose") or ""),
        leader_pose=str(data.get("leader_pose") or ""),
        time=time_source,
        mounts=(first, second),
    )


def guess_map(topics: Mapping[str, str]) -> BagMap:
    """A map from topic names and types alone: the first two range topics, a command, poses whose
    names say chair / leader (or person, tag, target)."""
    ranges = sorted(t for t, kind in topics.items() if kind in RANGE_TYPES)
    commands = sorted(t for t, kind in topics.items() if kind in COMMAND_TYPES)
    poses = sorted(t for t, kind in topics.items() if kind in POSE_TYPES)

    def named(*words: str) -> str:
        return next((t for t in poses if any(w in t.lower() for w in words)), "")

    radios = tuple(RadioTopics(t) for t in ranges[:2]) + (None,) * (2 - len(ranges[:2]))
    return BagMap(
        radios=radios,  # type: ignore[arg-type]
        command=next((t for t in commands if "cmd" in t), commands[0] if commands else ""),
        chair_pose=named("chair", "wheelchair", "robot", "base"),
        leader_pose=named("leader", "person", "tag", "target", "human"),
    )


@dataclass
class TopicSeries:
    """One topic's messages on the bag's clock: times (ns) and values (rows)."""

    times: npt.NDArray[np.int64]
    values: F64
    header_offset_s: float = math.nan
    """Median (log time − header stamp), when header stamps were used."""


@dataclass
class ImportReport:
    bag: str
    out: str
    ticks: int
    duration_s: float
    topics: dict[str, int] = field(default_factory=dict)
    """Messages used per mapped topic."""
    header_offsets_s: dict[str, float] = field(default_factory=dict)
    guessed: bool = False
    map_yaml: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "bag": self.bag,
            "out": self.out,
            "ticks": self.ticks,
            "duration_s": self.duration_s,
            "topics": self.topics,
            "header_offsets_s": self.header_offsets_s,
            "guessed_map": self.guessed,
        }


def _field(message: Any, path: str, topic: str) -> float:
    value = message
    try:
        for part in path.split("."):
            value = getattr(value, part)
        return float(value)
    except (AttributeError, TypeError, ValueError):
        kind = getattr(message, "__msgtype__", type(message).__name__)
        raise BagImportError(topic, f"its {kind} messages have no number at field {path!r}") from None


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def read_topics(reader: Any, bag_map: BagMap) -> dict[str, TopicSeries]:
    """Every mapped topic's messages as numbers on the bag's clock (see the module docstring)."""
    wanted = set(bag_map.topics())
    roles: dict[str, str] = {}
    for radio in bag_map.radios:
        if radio is not None:
            roles[radio.range] = "range:" + radio.range_field
            if radio.aoa:
                roles[radio.aoa] = f"aoa:{radio.aoa_field}:{radio.aoa_unit}"
    for topic in (bag_map.chair_pose, bag_map.leader_pose):
        if topic:
            roles[topic] = "pose"
    if bag_map.command:
        roles[bag_map.command] = "command"
    connections = [c for c in reader.connections if c.topic in wanted]
    rows: dict[str, list[tuple[int, int | None, tuple[float, ...]]]] = {t: [] for t in wanted}
    for connection, log_ns, raw in reader.messages(connections=connections):
        message = reader.deserialize(raw, connection.msgtype)
        header = getattr(message, "header", None)
        stamp = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec if header is not None else None
        role = roles[connection.topic]
        if role.startswith("range:"):
            value = _field(message, role.split(":", 1)[1], connection.topic)
            low, high = getattr(message, "min_range", 0.0), getattr(message, "max_range", 0.0)
            if high > low and not low <= value <= high:
                value = math.nan
            values: tuple[float, ...] = (value,)
        elif role.startswith("aoa:"):
            _, path, unit = role.split(":")
            angle = _field(message, path, connection.topic)
            values = (math.radians(angle) if unit == "deg" else angle,)
        elif role == "pose":
            pose = getattr(message, "pose", None)
            if pose is None or not hasattr(pose, "position"):
                raise BagImportError(
                    connection.topic, f"a pose topic must be PoseStamped, not {connection.msgtype}"
                )
            values = (pose.position.x, pose.position.y, _yaw(pose.orientation))
        else:
            twist = getattr(message, "twist", message)
            if not hasattr(twist, "linear"):
                raise BagImportError(
                    connection.topic, f"a command must be Twist or TwistStamped, not {connection.msgtype}"
                )
            values = (twist.linear.x, twist.angular.z)
        rows[connection.topic].append((log_ns, stamp, values))
    out = {}
    for topic, items in rows.items():
        if not items:
            continue
        logs = np.array([i[0] for i in items], np.int64)
        stamps = [i[1] for i in items]
        offset = math.nan
        if bag_map.time == "header" and all(s is not None and s > 0 for s in stamps):
            headers = np.array(stamps, np.int64)
            offset_ns = int(np.median(logs - headers))
            times = headers + offset_ns
            offset = offset_ns / 1e9
        else:
            times = logs
        order = np.argsort(times, kind="stable")
        out[topic] = TopicSeries(times[order], np.array([i[2] for i in items], np.float64)[order], offset)
    return out


def latest_at(series: TopicSeries, ticks: npt.NDArray[np.int64]) -> tuple[npt.NDArray[np.intp], F64]:
    """Per tick: the index of the latest message at or before it (-1: none yet) and its age (s)."""
    where = np.searchsorted(series.times, ticks, side="right") - 1
    age = np.where(where >= 0, (ticks - series.times[np.maximum(where, 0)]) / 1e9, np.inf)
    return where, age


def interpolate_pose(series: TopicSeries, ticks: npt.NDArray[np.int64]) -> tuple[F64, npt.NDArray[np.bool_]]:
    """``(N, 3)`` poses at the ticks (linear, yaw unwrapped), and where the topic covers the tick."""
    t = (series.times - series.times[0]) / 1e9
    at = (ticks - series.times[0]) / 1e9
    yaw = np.unwrap(series.values[:, 2])
    pose = np.stack(
        [np.interp(at, t, series.values[:, 0]), np.interp(at, t, series.values[:, 1]), np.interp(at, t, yaw)],
        1,
    )
    pose[:, 2] = (pose[:, 2] + math.pi) % (2 * math.pi) - math.pi
    inside = (ticks >= series.times[0]) & (ticks <= series.times[-1])
    return pose, inside


def tick_grid(series: Iterable[TopicSeries], period_s: float = TICK_PERIOD_S) -> npt.NDArray[np.int64]:
    """50 Hz ticks from the first to the last message of the mapped topics."""
    starts = [s.times[0] for s in series]
    ends = [s.times[-1] for s in series]
    first, last = int(min(starts)), int(max(ends))
    period = round(period_s * 1e9)
    return np.arange(first, last + 1, period, dtype=np.int64)


__all__ = [
    "BagImportError",
    "BagMap",
    "ImportReport",
    "RadioTopics",
    "TopicSeries",
    "guess_map",
    "interpolate_pose",
    "latest_at",
    "load_map",
    "read_topics",
    "tick_grid",
]
