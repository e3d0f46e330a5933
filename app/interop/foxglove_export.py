"""``followme export SESSION.mcap... --format foxglove --out DIR``: a copy of each session that opens
ready in Foxglove.

The copy holds every record of the session unchanged (schemas, channels, messages with their log
and publish times and sequence numbers, metadata, attachments), plus the 3D scene the live Foxglove
view streams (:mod:`app.interop.foxglove_scene`): ``/followme/scene`` (``foxglove.SceneUpdate``) and
``/followme/transforms`` (``foxglove.FrameTransforms``), protobuf as the SDK encodes them, and
``/followme/leader_offset`` (JSON: the leader's distance and angular offset), one update
every :data:`SCENE_EVERY_TICKS` ticks at the tick's stamp. With ``docs/foxglove/followme-layout.json``
a Foxglove user opens the copy and sees the chair, the radios and the leader moving.

Why a copy rather than the scene in every session (measured, ``docs/interop.md``): the scene adds
about 21 MB an hour at 25 Hz to a session of 47 MB an hour (+45 %), for pictures that are a pure
function of what the session already holds and of the radio mounts in its metadata; and a session with
protobuf channels in it no longer opens in rosbags (its MCAP reader expects ``ros2msg`` schemas
throughout), which followme's sessions promise. So sessions stay plain ROS 2 bags, and the copy is
made when someone wants to look (about 5 s for 10 minutes of session).

The scene is derived as the live view and the review derive it: the chair at its ground-truth pose
where the session has one, else dead-reckoned from the applied commands; the leader estimate fused as
the UI fuses it; readings older than 0.15 s drawn as stale.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator

import numpy as np
from foxglove.messages import FrameTransforms, SceneUpdate
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import followme
from app.evaluation.metrics import MAX_READING_AGE_S
from app.interop.foxglove_scene import (
    OFFSET_SCHEMA,
    OFFSET_TOPIC,
    SCENE_EVERY_TICKS,
    SCENE_TOPIC,
    TRANSFORMS_TOPIC,
    FoxgloveScene,
    RadioView,
    SceneFrame,
    leader_offset,
)
from app.review.derive import dead_reckon, leader_estimate_chair, session_mounts
from recorder.arrays import SessionArrays

COPY_RECORD = "followme_foxglove_copy"
"""Metadata record of the copy: its source, the scene's rate and the software that made it."""


def scene_frames(arrays: SessionArrays, every_ticks: int = SCENE_EVERY_TICKS) -> Iterator[SceneFrame]:
    """The scene of every ``every_ticks``-th tick of the session (by tick index, as live)."""
    mounts = session_mounts(arrays)
    pose = np.where(arrays.truth_valid[:, None], arrays.chair_pose, dead_reckon(arrays.applied, arrays.t))
    estimate = leader_estimate_chair(arrays, mounts)
    with np.errstate(invalid="ignore"):
        fresh = arrays.range_valid & (arrays.uwb_age <= MAX_READING_AGE_S)
    angle = fresh & arrays.aoa_valid
    for row in np.flatnonzero(arrays.index % every_ticks == 0).tolist():
        ex, ey = estimate[row]
        radios = tuple(
            RadioView(
                float(arrays.ranges[row, k]),
                float(arrays.aoas[row, k]),
                bool(fresh[row, k]),
                bool(angle[row, k]),
            )
            for k in (0, 1)
        )
        leader = arrays.leader_pose[row] if arrays.truth_valid[row] else None
        yield SceneFrame(
            stamp_ns=int(arrays.stamp_ns[row]),
            chair=(float(pose[row, 0]), float(pose[row, 1]), float(pose[row, 2])),
            radios=(radios[0], radios[1]),
            estimate=(float(ex), float(ey)) if math.isfinite(ex) and math.isfinite(ey) else None,
            leader=(float(leader[0]), float(leader[1])) if leader is not None else None,
        )


def write_foxglove_copy(
    source: str | os.PathLike[str],
    arrays: SessionArrays,
    target: str | os.PathLike[str],
    *,
    every_ticks: int = SCENE_EVERY_TICKS,
) -> int:
    """Copy the complete session ``source`` (read as ``arrays``) to ``target`` with the scene added.

    Returns how many scene updates were written. The copy's records keep the source's order; each
    scene update goes in just before the first source message of a later log time.
    """
    scene = FoxgloveScene(session_mounts(arrays))
    frames = iter(scene_frames(arrays, every_ticks))
    pending = next(frames, None)
    written = 0
    with open(source, "rb") as stream_in, open(target, "wb") as stream_out:
        reader = make_reader(stream_in)
        header = reader.get_header()
        writer = Writer(stream_out, compression=CompressionType.ZSTD)
        writer.start(
            profile=header.profile,
            library=f"followme {followme.__version__} foxglove copy (from {header.library})",
        )
        scene_schema = SceneUpdate.get_schema()
        transforms_schema = FrameTransforms.get_schema()
        scene_channel = writer.register_channel(
            SCENE_TOPIC,
            "protobuf",
            writer.register_schema(scene_schema.name, scene_schema.encoding, scene_schema.data),
        )
        transforms_channel = writer.register_channel(
            TRANSFORMS_TOPIC,
            "protobuf",
            writer.register_schema(
                transforms_schema.name, transforms_schema.encoding, transforms_schema.data
            ),
        )
        offset_channel = writer.register_channel(
            OFFSET_TOPIC,
            "json",
            writer.register_schema("followme.LeaderOffset", "jsonschema", json.dumps(OFFSET_SCHEMA).encode()),
        )
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}

        def add_scene(until_ns: float) -> None:
            nonlocal pending, written
            while pending is not None and pending.stamp_ns <= until_ns:
                stamp = pending.stamp_ns
                writer.add_message(transforms_channel, stamp, scene.transforms(pending).encode(), stamp)
                writer.add_message(scene_channel, stamp, scene.update(pending).encode(), stamp)
                writer.add_message(offset_channel, stamp, json.dumps(leader_offset(pending)).encode(), stamp)
                written += 1
                pending = next(frames, None)

        for schema, channel, message in reader.iter_messages(log_time_order=True):
            add_scene(message.log_time)
            if channel.id not in channel_ids:
                if schema is not None and schema.id not in schema_ids:
                    schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schema_ids[schema.id] if schema is not None else 0,
                    dict(channel.metadata),
                )
            writer.add_message(
                channel_ids[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        add_scene(math.inf)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        writer.add_metadata(
            COPY_RECORD,
            {
                "source": os.path.abspath(source),
                "scene_hz": f"{50 / every_ticks:g}",
                "software_version": followme.__version__,
            },
        )
        for attachment in reader.iter_attachments():
            writer.add_attachment(
                attachment.create_time,
                attachment.log_time,
                attachment.name,
                attachment.media_type,
                attachment.data,
            )
        writer.finish()  # type: ignore[no-untyped-call]
    return written


__all__ = ["COPY_RECORD", "scene_frames", "write_foxglove_copy"]
