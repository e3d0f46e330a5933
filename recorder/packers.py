"""Fixed-layout CDR packers for the per-tick message types, byte for byte what rosbags writes.

Every tick writes six to eight messages whose layout never changes within a session: the header's
``frame_id`` is constant per topic and every other field is a fixed-size primitive. For such a message
CDR is one ``struct`` format, so a tick's messages are packed by C code instead of by rosbags' generated
Python serializers walking nested message objects. In a simulation running 200× real time that is the
difference between meeting and missing the target (measured: ~32 → ~8 µs per tick).

rosbags stays the reference: the layouts are derived from the message definitions in
``recorder.schemas`` following the CDR rules (little-endian, each primitive aligned to its size from the
start of the payload, after the 4-byte encapsulation header), and ``tests/test_recorder_packers.py``
checks, over random values, that every packer's bytes equal ``Typestore.serialize_cdr``'s. Messages with
variable-length content (events) are serialized by rosbags.
"""

from __future__ import annotations

import math
import struct

from recorder.model import Command, Pose2D, Tick, TickFlag, UwbReading

_ENCAPSULATION = "BBxx"
"""CDR little-endian encapsulation header ``00 01 00 00`` (packed with the values 0, 1)."""

_INTERVENTION = int(TickFlag.INTERVENTION)
_SIZES = {"b": 1, "B": 1, "?": 1, "h": 2, "H": 2, "i": 4, "I": 4, "q": 8, "Q": 8, "d": 8}


class _Layout:
    """Builds a struct format field by field, inserting CDR alignment padding."""

    def __init__(self) -> None:
        self.parts = [_ENCAPSULATION]
        self.offset = 0

    def field(self, code: str) -> _Layout:
        size = _SIZES[code]
        pad = -self.offset % size
        if pad:
            self.parts.append(f"{pad}x")
        self.parts.append(code)
        self.offset += pad + size
        return self

    def fields(self, codes: str) -> _Layout:
        for code in codes:
            self.field(code)
        return self

    def string(self, text: str) -> _Layout:
        """A constant CDR string: uint32 length (with the NUL), the bytes, the NUL."""
        self.field("I")
        size = len(text.encode()) + 1
        self.parts.append(f"{size}s")
        self.offset += size
        return self

    def header(self, frame_id: str) -> _Layout:
        """``std_msgs/Header``: ``builtin_interfaces/Time stamp`` (int32 sec, uint32 nanosec), frame_id."""
        return self.fields("iI").string(frame_id)

    def build(self) -> struct.Struct:
        return struct.Struct("<" + "".join(self.parts))


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """A rotation of ``yaw`` about z as ``(x, y, z, w)``; a NaN or infinite yaw gives NaN z and w."""
    if not math.isfinite(yaw):
        return 0.0, 0.0, math.nan, math.nan
    half = 0.5 * yaw
    return 0.0, 0.0, math.sin(half), math.cos(half)


def _frame(frame_id: str) -> tuple[int, bytes]:
    data = frame_id.encode()
    return len(data) + 1, data


class TwistStampedPacker:
    """``geometry_msgs/msg/TwistStamped`` with linear.x = v and angular.z = omega (others 0)."""

    def __init__(self, frame_id: str) -> None:
        self._struct = _Layout().header(frame_id).fields("dddddd").build()
        self._frame = _frame(frame_id)

    def pack(self, sec: int, nanosec: int, command: Command) -> bytes:
        length, frame = self._frame
        v, omega = float(command.v), float(command.omega)
        return self._struct.pack(0, 1, sec, nanosec, length, frame, v, 0.0, 0.0, 0.0, 0.0, omega)


class PoseStampedPacker:
    """``geometry_msgs/msg/PoseStamped`` for a planar pose: position (x, y, 0), yaw as quaternion (z, w)."""

    def __init__(self, frame_id: str) -> None:
        self._struct = _Layout().header(frame_id).fields("ddddddd").build()
        self._frame = _frame(frame_id)

    def pack(self, sec: int, nanosec: int, pose: Pose2D) -> bytes:
        length, frame = self._frame
        _, _, qz, qw = yaw_to_quaternion(float(pose.yaw))
        return self._struct.pack(
            0, 1, sec, nanosec, length, frame, float(pose.x), float(pose.y), 0.0, 0.0, 0.0, qz, qw
        )


class UwbMeasurementPacker:
    """``followme_msgs/msg/UwbMeasurement`` (field order as in ``recorder.schemas.MSG_DEFINITIONS``)."""

    def __init__(self, frame_id: str, radio: int) -> None:
        self._struct = _Layout().header(frame_id).fields("Bdd??d").fields("iI").build()
        self._frame = _frame(frame_id)
        self._radio = radio

    def pack(self, sec: int, nanosec: int, reading: UwbReading) -> bytes:
        length, frame = self._frame
        received_sec, received_nanosec = divmod(int(reading.stamp_ns), 1_000_000_000)
        return self._struct.pack(
            0, 1, sec, nanosec, length, frame, self._radio, float(reading.range_m), float(reading.aoa_rad),
            bool(reading.range_valid), bool(reading.aoa_valid), float(reading.age_s), received_sec,
            received_nanosec,
        )  # fmt: skip


class TickStatePacker:
    """``followme_msgs/msg/TickState`` (field order as in ``recorder.schemas.MSG_DEFINITIONS``)."""

    def __init__(self, frame_id: str) -> None:
        self._struct = _Layout().header(frame_id).fields("QBI??d?d").build()
        self._frame = _frame(frame_id)

    def pack(self, sec: int, nanosec: int, tick: Tick) -> bytes:
        length, frame = self._frame
        flags = int(tick.flags)  # int arithmetic, not IntFlag's: this runs for every tick
        return self._struct.pack(
            0, 1, sec, nanosec, length, frame, int(tick.index), int(tick.mode), flags,
            (flags & _INTERVENTION) != 0, tick.human is not None, float(tick.human_age_s),
            tick.controller is not None, float(tick.lateness_s),
        )  # fmt: skip
