"""The chair's 3D scene in Foxglove's own schemas: ``foxglove.SceneUpdate`` and ``foxglove.FrameTransforms``.

One builder serves the live Foxglove server (:mod:`app.ui.foxglove_bridge`, from each tick) and the
``followme export --format foxglove`` copy of a session (:mod:`app.interop.foxglove_export`, from the
session's arrays), so a layout made on a live chair shows a recorded one the same way.

Frames follow the session's own ``frame_id`` s (:mod:`recorder.schemas`), so the recorded
``PoseStamped`` and ``UwbMeasurement`` topics sit in the same tree:

- ``world`` → ``base_link``: the chair's pose, ground truth where the session has it (simulation),
  else dead-reckoned from the applied commands, as the followme UI's scene does;
- ``base_link`` → ``uwb_1`` / ``uwb_2``: the radios at their mounts (position and boresight yaw).

The scene topic holds one entity per thing drawn, each replaced on every update (same ``id``):
the chair (a box and its heading), each radio (a small box, coloured by its reading: green fresh,
amber angle missing, grey stale or invalid), its range as a translucent disc on the floor, its angle of
arrival as an arrow of the measured length, the fused leader estimate (a sphere, in ``base_link``,
fused as :func:`app.sim.geometry.estimate_leader` fuses it) and, in simulation, the true leader (in
``world``). Discs rather than ring outlines: one primitive each instead of a polyline of tens of
points, which keeps a scene update near 1 kB.

The messages are built and encoded by ``foxglove-sdk`` (protobuf, in its native code): no hand-written
serialization here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from app.sim.geometry import RadioMount
from recorder.schemas import BASE_FRAME, UWB_FRAMES, WORLD_FRAME

SCENE_TOPIC = "/followme/scene"
TRANSFORMS_TOPIC = "/followme/transforms"
SCENE_EVERY_TICKS = 2
"""A scene update every second tick (25 Hz, the UI's own scene rate), live and in a session's copy:
the same tick index picks the same ticks in both."""
OFFSET_TOPIC = "/followme/leader_offset"
"""The leader's distance and angular offset from the chair, estimated and (in simulation) true: what
the paper's Table II scores, as a small JSON message a Foxglove plot reads directly."""

OFFSET_SCHEMA: dict[str, object] = {
    "title": "followme.LeaderOffset",
    "type": "object",
    "properties": {
        "distance_m": {"type": ["number", "null"], "description": "fused estimate: distance from base_link"},
        "angle_deg": {"type": ["number", "null"], "description": "fused estimate: bearing, left positive"},
        "true_distance_m": {"type": ["number", "null"], "description": "ground truth (simulation)"},
        "true_angle_deg": {"type": ["number", "null"], "description": "ground truth (simulation)"},
    },
}

RADIO_HEIGHT_M = 0.5
"""Where the radios are drawn above the floor (the followme UI draws them there too)."""

RGB = tuple[float, float, float]
FRESH: RGB = (0.18, 0.7, 0.3)
NO_ANGLE: RGB = (0.95, 0.65, 0.1)
STALE: RGB = (0.55, 0.55, 0.55)
CHAIR: RGB = (0.35, 0.43, 0.63)
HEADING: RGB = (0.12, 0.12, 0.12)
ESTIMATE: RGB = (0.85, 0.2, 0.55)
LEADER: RGB = (0.95, 0.45, 0.1)


@dataclass(frozen=True)
class RadioView:
    """One radio's reading as the scene shows it."""

    range_m: float
    aoa_rad: float
    range_ok: bool
    """A valid range, fresh enough to act on."""
    aoa_ok: bool
    """A valid angle of arrival with that range."""


@dataclass(frozen=True)
class SceneFrame:
    """What one scene update shows: the chair's pose, the radios, the estimate and the truth."""

    stamp_ns: int
    chair: tuple[float, float, float]
    """``(x, y, yaw)`` of ``base_link`` in ``world``."""
    radios: tuple[RadioView, RadioView]
    estimate: tuple[float, float] | None
    """The fused leader estimate in ``base_link`` (``None``: the radios say nothing about direction)."""
    leader: tuple[float, float] | None = None
    """The true leader in ``world`` (simulation only)."""


def leader_offset(frame: SceneFrame) -> dict[str, float | None]:
    """The message of :data:`OFFSET_TOPIC` for ``frame`` (``None`` where there is nothing to say)."""
    out: dict[str, float | None] = dict.fromkeys(
        ("distance_m", "angle_deg", "true_distance_m", "true_angle_deg")
    )
    if frame.estimate is not None:
        ex, ey = frame.estimate
        out["distance_m"] = round(math.hypot(ex, ey), 4)
        out["angle_deg"] = round(math.degrees(math.atan2(ey, ex)), 3)
    if frame.leader is not None:
        x, y, yaw = frame.chair
        dx, dy = frame.leader[0] - x, frame.leader[1] - y
        forward, left = math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy
        out["true_distance_m"] = round(math.hypot(forward, left), 4)
        out["true_angle_deg"] = round(math.degrees(math.atan2(left, forward)), 3)
    return out


def _timestamp(stamp_ns: int) -> Timestamp:
    return Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)


def _yaw(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def _color(rgb: RGB, alpha: float = 1.0) -> Color:
    return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=_yaw(yaw))


class FoxgloveScene:
    """Builds the scene and the frame transforms for one chair (its radio mounts)."""

    def __init__(self, mounts: Sequence[RadioMount]) -> None:
        if len(mounts) != 2:
            raise ValueError(f"the scene draws two radios, got {len(mounts)} mounts")
        self.mounts = tuple(mounts)

    def transforms(self, frame: SceneFrame) -> FrameTransforms:
        """``world`` → ``base_link`` → ``uwb_1`` / ``uwb_2`` at the frame's stamp."""
        stamp = _timestamp(frame.stamp_ns)
        x, y, yaw = frame.chair
        out = [
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD_FRAME,
                child_frame_id=BASE_FRAME,
                translation=Vector3(x=x, y=y, z=0.0),
                rotation=_yaw(yaw),
            )
        ]
        for name, mount in zip(UWB_FRAMES, self.mounts, strict=True):
            out.append(
                FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=BASE_FRAME,
                    child_frame_id=name,
                    translation=Vector3(x=mount.x, y=mount.y, z=RADIO_HEIGHT_M),
                    rotation=_yaw(mount.yaw),
                )
            )
        return FrameTransforms(transforms=out)

    def update(self, frame: SceneFrame) -> SceneUpdate:
        """Every entity of the scene, replacing the previous update's."""
        stamp = _timestamp(frame.stamp_ns)
        entities = [self._chair(stamp)]
        entities += [
            self._radio(stamp, k + 1, name, radio)
            for k, (name, radio) in enumerate(zip(UWB_FRAMES, frame.radios, strict=True))
        ]
        spheres = []
        if frame.estimate is not None:
            ex, ey = frame.estimate
            spheres.append(
                SpherePrimitive(
                    pose=_pose(ex, ey, 0.9), size=Vector3(x=0.3, y=0.3, z=0.3), color=_color(ESTIMATE, 0.9)
                )
            )
        entities.append(
            SceneEntity(
                timestamp=stamp, frame_id=BASE_FRAME, id="leader_estimate", frame_locked=True, spheres=spheres
            )
        )
        leader = []
        if frame.leader is not None:
            lx, ly = frame.leader
            leader.append(
                CylinderPrimitive(
                    pose=_pose(lx, ly, 0.85), size=Vector3(x=0.4, y=0.4, z=1.7), color=_color(LEADER)
                )
            )
        entities.append(
            SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="leader_truth", cylinders=leader)
        )
        return SceneUpdate(entities=entities)

    @staticmethod
    def _chair(stamp: Timestamp) -> SceneEntity:
        body = CubePrimitive(
            pose=_pose(0.0, 0.0, 0.25), size=Vector3(x=0.9, y=0.6, z=0.5), color=_color(CHAIR)
        )
        heading = ArrowPrimitive(
            pose=_pose(0.3, 0.0, 0.55),
            shaft_length=0.5,
            shaft_diameter=0.06,
            head_length=0.12,
            head_diameter=0.14,
            color=_color(HEADING),
        )
        return SceneEntity(
            timestamp=stamp,
            frame_id=BASE_FRAME,
            id="chair",
            frame_locked=True,
            cubes=[body],
            arrows=[heading],
        )

    @staticmethod
    def _radio(stamp: Timestamp, number: int, frame_id: str, radio: RadioView) -> SceneEntity:
        colour = FRESH if radio.range_ok and radio.aoa_ok else NO_ANGLE if radio.range_ok else STALE
        box = CubePrimitive(
            pose=_pose(0.0, 0.0, 0.0), size=Vector3(x=0.12, y=0.08, z=0.05), color=_color(colour)
        )
        discs, rays = [], []
        if radio.range_ok and math.isfinite(radio.range_m):
            r = max(radio.range_m, 1e-3)
            discs.append(  # on the floor, RADIO_HEIGHT_M below the radio
                CylinderPrimitive(
                    pose=_pose(0.0, 0.0, -RADIO_HEIGHT_M + 0.01 * number),
                    size=Vector3(x=2 * r, y=2 * r, z=0.005),
                    color=_color(colour, 0.12),
                )
            )
            if radio.aoa_ok and math.isfinite(radio.aoa_rad):
                head = min(0.25, 0.3 * r)
                rays.append(
                    ArrowPrimitive(
                        pose=_pose(0.0, 0.0, 0.0, radio.aoa_rad),
                        shaft_length=max(r - head, 1e-3),
                        shaft_diameter=0.03,
                        head_length=head,
                        head_diameter=0.1,
                        color=_color(colour),
                    )
                )
        return SceneEntity(
            timestamp=stamp,
            frame_id=frame_id,
            id=f"radio_{number}",
            frame_locked=True,
            cubes=[box],
            cylinders=discs,
            arrows=rays,
        )


__all__ = [
    "OFFSET_SCHEMA",
    "OFFSET_TOPIC",
    "SCENE_EVERY_TICKS",
    "SCENE_TOPIC",
    "TRANSFORMS_TOPIC",
    "FoxgloveScene",
    "RadioView",
    "SceneFrame",
    "leader_offset",
]
