"""``import_bag``: a ROS bag (any that rosbags reads) → one followme session.

How topics are chosen, timed and resampled: :mod:`app.interop.bag_import`.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from app.interop.bag_import import (
    BagImportError,
    BagMap,
    ImportReport,
    TopicSeries,
    guess_map,
    interpolate_pose,
    latest_at,
    load_map,
    read_topics,
    tick_grid,
)
from recorder.model import (
    INVALID_READING,
    STOP,
    Command,
    Event,
    EventKind,
    GroundTruth,
    Mode,
    Observation,
    Pose2D,
    Tick,
    TickFlag,
    UwbReading,
)
from recorder.writer import SessionWriter

FRESH_S = 0.15
COMMAND_FRESH_S = 0.25
ANGLE_MATCH_NS = 150_000_000
"""An angle counts for a range only if it was measured within this of it (a dead angle topic does not
lend its last value to every later range)."""


def open_bag(path: str | os.PathLike[str]) -> object:
    """An ``AnyReader`` over ``path`` (types from the bag, else the ROS 2 Humble standard messages)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    name = Path(path)
    if not name.exists():
        raise BagImportError(
            name, "no such bag (a ROS 1 .bag file, or a ROS 2 bag folder or .mcap/.db3 file)"
        )
    target = name.parent if name.suffix == ".db3" else name
    return AnyReader([target], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def import_bag(
    bag: str | os.PathLike[str],
    out: str | os.PathLike[str],
    map_path: str | os.PathLike[str] | None = None,
    *,
    name: str = "",
) -> ImportReport:
    from rosbags.highlevel import AnyReaderError

    reader = open_bag(bag)
    try:
        with reader as opened:  # type: ignore[attr-defined]
            topics = {c.topic: c.msgtype for c in opened.connections}
            bag_map = load_map(map_path) if map_path is not None else guess_map(topics)
            missing = [t for t in bag_map.topics() if t not in topics]
            if missing:
                raise BagImportError(map_path or bag, f"topic(s) not in the bag: {', '.join(missing)}")
            if all(r is None for r in bag_map.radios):
                raise BagImportError(bag, "no range topic found to import as a radio (give a --map)")
            series = read_topics(opened, bag_map)
    except AnyReaderError as exc:
        raise BagImportError(bag, f"rosbags cannot read it: {exc}") from None
    radio_series = [series.get(r.range) if r is not None else None for r in bag_map.radios]
    if all(s is None for s in radio_series):
        raise BagImportError(bag, "the mapped range topics hold no messages")
    ticks = tick_grid([s for s in series.values() if len(s.times)])
    _write(out=out, bag=bag, bag_map=bag_map, series=series, ticks=ticks, name=name or Path(out).stem)
    return ImportReport(
        bag=os.fspath(bag),
        out=os.fspath(out),
        ticks=len(ticks),
        duration_s=(ticks[-1] - ticks[0]) / 1e9 if len(ticks) else 0.0,
        topics={t: len(s.times) for t, s in series.items()},
        header_offsets_s={
            t: s.header_offset_s for t, s in series.items() if math.isfinite(s.header_offset_s)
        },
        guessed=map_path is None,
        map_yaml=bag_map.as_yaml(),
    )


def _readings(bag_map: BagMap, series: dict[str, TopicSeries], ticks: np.ndarray) -> list[list[UwbReading]]:
    """Per radio, per tick, the reading the loop would have seen."""
    out = []
    for radio in bag_map.radios:
        source = series.get(radio.range) if radio is not None else None
        if radio is None or source is None:
            out.append([INVALID_READING] * len(ticks))
            continue
        where, age = latest_at(source, ticks)
        angle = series.get(radio.aoa) if radio.aoa else None
        a_where, _ = latest_at(angle, ticks) if angle is not None else (None, None)
        readings = []
        for k in range(len(ticks)):
            i = int(where[k])
            if i < 0:
                readings.append(INVALID_READING)
                continue
            value = float(source.values[i, 0])
            aoa = math.nan
            if angle is not None and a_where is not None and a_where[k] >= 0:
                j = int(a_where[k])
                if abs(int(angle.times[j]) - int(source.times[i])) <= ANGLE_MATCH_NS:  # the same round
                    aoa = float(angle.values[j, 0])
            valid = math.isfinite(value)
            readings.append(
                UwbReading(
                    value if valid else math.nan,
                    aoa if valid else math.nan,
                    valid,
                    valid and math.isfinite(aoa),
                    float(age[k]),
                    int(source.times[i]),
                )
            )
        out.append(readings)
    return out


def _write(
    *,
    out: str | os.PathLike[str],
    bag: str | os.PathLike[str],
    bag_map: BagMap,
    series: dict[str, TopicSeries],
    ticks: np.ndarray,
    name: str,
) -> None:
    readings = _readings(bag_map, series, ticks)
    command = series.get(bag_map.command) if bag_map.command else None
    c_where, c_age = latest_at(command, ticks) if command is not None else (None, None)
    chair = series.get(bag_map.chair_pose) if bag_map.chair_pose else None
    leader = series.get(bag_map.leader_pose) if bag_map.leader_pose else None
    truth_ok = np.zeros(len(ticks), bool)
    if chair is not None and leader is not None:
        chair_xy, chair_in = interpolate_pose(chair, ticks)
        leader_xy, leader_in = interpolate_pose(leader, ticks)
        truth_ok = chair_in & leader_in
    metadata = {
        "session_name": name,
        "source": "import",
        "imported_from": os.path.abspath(bag),
        "import_map": bag_map.as_yaml(),
        "controller": "recorded",
        "radio_mounts": json.dumps([{"x": m[0], "y": m[1], "yaw": m[2]} for m in bag_map.mounts]),
    }
    with SessionWriter(out, metadata) as writer:
        for k, stamp in enumerate(ticks.tolist()):
            human = None
            human_age = math.inf
            if command is not None and c_where is not None and c_age is not None and c_where[k] >= 0:
                v, omega = command.values[int(c_where[k])]
                human, human_age = Command(float(v), float(omega)), float(c_age[k])
            applied = human if human is not None and human_age <= COMMAND_FRESH_S else STOP
            pair = (readings[0][k], readings[1][k])
            fresh = any(r.range_valid and r.age_s <= FRESH_S for r in pair)
            truth = None
            if truth_ok[k]:
                truth = GroundTruth(
                    Pose2D(*(float(v) for v in leader_xy[k])), Pose2D(*(float(v) for v in chair_xy[k]))
                )
            events = (
                (Event(EventKind.SESSION_START, f"imported from {Path(bag).name}", stamp),) if k == 0 else ()
            )
            writer.write(
                Tick(
                    index=k,
                    stamp_ns=stamp,
                    mode=Mode.MANUAL,
                    observation=Observation(pair, stamp),
                    applied=applied,
                    human=human,
                    human_age_s=human_age,
                    flags=TickFlag.NONE if fresh else TickFlag.STALE_UWB,
                    truth=truth,
                    events=events,
                )
            )


__all__ = ["import_bag", "open_bag"]
