"""Nooploop LinkTrack AoA: the binary ``NodeFrame0`` the radio streams (921600 baud by default).

One frame, little-endian throughout (the layout of Nooploop's LinkTrack AoA protocol)::

    0   0x55            frame header
    1   0x07            function mark (AoA NodeFrame0)
    2   u16             frame length in bytes, header to checksum inclusive
    4   u8  role        5   u8  id
    6   u32 local time (ms)     10  u32 system time (ms)     14  4 bytes reserved
    18  u16 supply voltage (mV) 20  u8  node count n
    21  n × 11 bytes, one per measured node:
            u8 role, u8 id, int24 distance (mm), int16 angle (0.01°), u8 fp_rssi, u8 rx_rssi, 2 reserved
    21 + 11n  u8 checksum: the sum of every byte before it, modulo 256

:class:`NodeFrame0Parser` takes bytes as they arrive and returns one measurement per node of each
frame that checks out: header, a length consistent with the node count, and the checksum. Anything
else is skipped byte by byte until the next header (resynchronisation), and counted. A one-byte sum
catches every single-bit error, but a frame cut off and followed by the next one fails the sum only
255 times in 256; the length and node-count check and a plausible value range catch most of the rest.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from app.devices.measurement import ParserStats, RadioMeasurement

HEADER = 0x55
FUNCTION_MARK = 0x07
FIXED_PART = 21
NODE_SIZE = 11
MAX_NODES = 32
"""More nodes than this in one frame is not a follow-me setup: the length is taken as garbage."""
MAX_RANGE_M = 500.0
BAUD = 921600
_FIXED = struct.Struct("<BBHBBIIxxxxHB")
_NODE_TAIL = struct.Struct("<hBBxx")


@dataclass(frozen=True, slots=True)
class NodeReading:
    """One node of a frame, in the frame's units converted to SI (the emulator's input)."""

    node_id: int
    distance_m: float
    angle_deg: float
    fp_rssi: int = 160
    rx_rssi: int = 160
    role: int = 1


def frame_length(nodes: int) -> int:
    return FIXED_PART + NODE_SIZE * nodes + 1


def encode_node_frame0(
    nodes: list[NodeReading],
    *,
    role: int = 2,
    radio_id: int = 0,
    local_time_ms: int = 0,
    system_time_ms: int = 0,
    voltage_mv: int = 5000,
) -> bytes:
    """The bytes of one frame (what the radio sends)."""
    length = frame_length(len(nodes))
    body = bytearray(
        _FIXED.pack(
            HEADER,
            FUNCTION_MARK,
            length,
            role,
            radio_id,
            local_time_ms & 0xFFFFFFFF,
            system_time_ms & 0xFFFFFFFF,
            voltage_mv,
            len(nodes),
        )
    )
    for node in nodes:
        millimetres = round(node.distance_m * 1000.0)
        body += bytes((node.role & 0xFF, node.node_id & 0xFF))
        body += (millimetres & 0xFFFFFF).to_bytes(3, "little")
        body += _NODE_TAIL.pack(round(node.angle_deg * 100.0), node.fp_rssi & 0xFF, node.rx_rssi & 0xFF)
    body.append(sum(body) & 0xFF)
    return bytes(body)


class NodeFrame0Parser:
    """Streaming decoder: ``feed(bytes, received_ns)`` returns the measurements completed by them."""

    def __init__(self, max_buffer: int = 1 << 16) -> None:
        self.stats = ParserStats()
        self._buffer = bytearray()
        self._max_buffer = max_buffer

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buffer)

    def feed(self, data: bytes, received_ns: int) -> list[RadioMeasurement]:
        buffer = self._buffer
        buffer += data
        out: list[RadioMeasurement] = []
        while True:
            start = buffer.find(bytes((HEADER, FUNCTION_MARK)))
            if start < 0:
                keep = 1 if buffer.endswith(bytes((HEADER,))) else 0  # a header may be split
                self.stats.garbage_bytes += len(buffer) - keep
                del buffer[: len(buffer) - keep]
                break
            if start:
                self.stats.garbage_bytes += start
                del buffer[:start]
            if len(buffer) < 4:
                break
            length = buffer[2] | (buffer[3] << 8)
            nodes, extra = divmod(length - FIXED_PART - 1, NODE_SIZE)
            if length < FIXED_PART + 1 or extra or nodes > MAX_NODES:
                self._skip("bad_length")
                continue
            if len(buffer) < length:
                if len(buffer) > self._max_buffer:  # cannot happen with MAX_NODES; a guard all the same
                    self._skip("overflow")
                    continue
                break
            frame = bytes(buffer[:length])
            if sum(frame[:-1]) & 0xFF != frame[-1]:
                self._skip("checksum")
                continue
            if frame[20] != nodes:
                self._skip("node_count")
                continue
            decoded = _decode_nodes(frame, nodes, received_ns)
            if decoded is None:
                self._skip("implausible_value")
                continue
            del buffer[:length]
            self.stats.good += 1
            out += decoded
        return out

    def _skip(self, reason: str) -> None:
        """Reject the frame that starts here and look for the next header after its first byte."""
        self.stats.reject(reason)
        del self._buffer[:1]
        self.stats.garbage_bytes += 1


def _decode_nodes(frame: bytes, nodes: int, received_ns: int) -> list[RadioMeasurement] | None:
    out = []
    for k in range(nodes):
        at = FIXED_PART + k * NODE_SIZE
        node_id = frame[at + 1]
        millimetres = int.from_bytes(frame[at + 2 : at + 5], "little", signed=True)
        angle_centideg, _fp, _rx = _NODE_TAIL.unpack_from(frame, at + 5)
        distance = millimetres / 1000.0
        angle = angle_centideg / 100.0
        if not (0.0 <= distance <= MAX_RANGE_M and -180.0 <= angle <= 180.0):
            return None
        out.append(RadioMeasurement(distance, math.radians(angle), received_ns, tag=str(node_id)))
    return out


__all__ = ["BAUD", "NodeFrame0Parser", "NodeReading", "encode_node_frame0", "frame_length"]
