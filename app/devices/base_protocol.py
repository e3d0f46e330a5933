"""The chair's motor controller protocol: NMEA-style sentences over a serial line (115200 8N1).

Every sentence is ``$FM<kind>,<fields>*<checksum>\\r\\n``: the checksum is the XOR of every byte
between ``$`` and ``*``, as two upper-case hex digits (what GPS receivers do, so any serial terminal
and a 20-line microcontroller routine can read and write it). Integers only, in SI milli-units.

Host (followme) → controller:

``$FMV,<seq>,<v_mm_s>,<w_mrad_s>*CS``
    Velocity command, 50 times a second: forward speed (mm/s) and yaw rate (mrad/s, positive to
    the left). ``seq`` counts 0–65535 and wraps; a command older than the last one applied is ignored.
``$FMH,<seq>*CS``
    Heartbeat: "the host is alive, hold still" (sent when the host has nothing to command).

Controller → host:

``$FMA,<seq>,<left_mm_s>,<right_mm_s>,<status>*CS``
    Acknowledgement of command ``seq`` (or heartbeat), with the wheel speeds the controller measured.
    ``status`` is a bit set: 1 the controller's own timeout has stopped the chair, 2 its hardware
    e-stop is pressed, 4 a drive fault.
``$FMJ,<x_permille>,<y_permille>,<buttons>*CS``
    The chair's own joystick (when the controller reads it): x forward, y to the left, -1000..1000.
``$FMB,<protocol>,<firmware>*CS``
    Protocol version ``1`` and a firmware name: sent after reset, and again when commands resume after
    the controller's timeout (so a host that reconnects learns who it talks to).

The controller stops the chair by itself when no valid ``FMV`` or ``FMH`` arrived for its timeout
(200 ms by default): a host that hangs, a cable that falls out and a USB hub that resets all stop the
chair without the host's help. ``docs/hardware.md`` has the wiring and a reference firmware.
"""

from __future__ import annotations

from dataclasses import dataclass

PROTOCOL_VERSION = 1
BAUD = 115200
STATUS_TIMEOUT = 1
STATUS_ESTOP = 2
STATUS_FAULT = 4
SEQ_MODULO = 1 << 16


def checksum(body: str) -> str:
    value = 0
    for byte in body.encode("ascii", errors="replace"):
        value ^= byte
    return f"{value:02X}"


def sentence(kind: str, *fields: int | str) -> bytes:
    body = ",".join([f"FM{kind}", *(str(f) for f in fields)])
    return f"${body}*{checksum(body)}\r\n".encode("ascii")


@dataclass(frozen=True, slots=True)
class Sentence:
    kind: str
    """One letter: ``V``, ``H``, ``A``, ``J``, ``B``."""
    fields: tuple[str, ...]


class SentenceParseError(ValueError):
    """``reason`` is a short, stable key for the driver's counters."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


def parse_sentence(line: str) -> Sentence:
    """One line (without its line end) → :class:`Sentence`; raises :class:`SentenceParseError`."""
    line = line.strip()
    if not line.startswith("$FM") or "*" not in line:
        raise SentenceParseError("not_a_sentence")
    body, _, given = line[1:].rpartition("*")
    if checksum(body) != given:  # upper-case hex, exactly: a flipped case bit is an error too
        raise SentenceParseError("checksum")
    parts = body.split(",")
    kind = parts[0][2:]
    if len(kind) != 1:
        raise SentenceParseError("unknown_sentence")
    return Sentence(kind, tuple(parts[1:]))


def command_sentence(seq: int, v_mps: float, omega_rps: float) -> bytes:
    return sentence("V", seq % SEQ_MODULO, round(v_mps * 1000.0), round(omega_rps * 1000.0))


def heartbeat_sentence(seq: int) -> bytes:
    return sentence("H", seq % SEQ_MODULO)


def ack_sentence(seq: int, left_mps: float, right_mps: float, status: int) -> bytes:
    return sentence("A", seq % SEQ_MODULO, round(left_mps * 1000.0), round(right_mps * 1000.0), status)


def joystick_sentence(x: float, y: float, buttons: int = 0) -> bytes:
    return sentence("J", round(max(-1.0, min(1.0, x)) * 1000), round(max(-1.0, min(1.0, y)) * 1000), buttons)


def newer(seq: int, than: int) -> bool:
    """Sequence ``seq`` comes after ``than`` (modulo 2^16, within half the range)."""
    return 0 < (seq - than) % SEQ_MODULO < SEQ_MODULO // 2


__all__ = [
    "BAUD",
    "PROTOCOL_VERSION",
    "STATUS_ESTOP",
    "STATUS_FAULT",
    "STATUS_TIMEOUT",
    "Sentence",
    "SentenceParseError",
    "ack_sentence",
    "checksum",
    "command_sentence",
    "heartbeat_sentence",
    "joystick_sentence",
    "newer",
    "parse_sentence",
    "sentence",
]
