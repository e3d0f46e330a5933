"""Decawave DWM1001 (PANS firmware) ``lec`` output: distances as CSV lines, ranges only.

After the shell command ``lec`` the module prints one line per ranging round::

    DIST,2,AN0,1151,0.00,0.00,0.00,1.87,AN1,0CA8,0.00,0.00,0.00,2.41,POS,1.10,2.20,0.90,85

``DIST,<n>`` then per peer ``AN<k>,<id hex>,<x>,<y>,<z>,<distance m>``, and a ``POS,...`` position
when the location engine has one (ignored here). The chair's radio measures the leader's module, so
each peer's distance is a measurement tagged with its id; there is no angle (an ``R`` input set uses
it as it is, and an ``A`` or ``RA`` policy still gets a direction from two radios' ranges by
trilateration, see :func:`app.sim.geometry.estimate_leader`).
"""

from __future__ import annotations

import math
import re

from app.devices.lines import LineBuffer
from app.devices.measurement import ParserStats, RadioMeasurement

BAUD = 115200
MAX_RANGE_M = 500.0
_HEX_ID = re.compile(r"[0-9A-Fa-f]{1,16}")


def lec_line(peers: list[tuple[str, float]], position: tuple[float, float, float] | None = None) -> str:
    """One ``lec`` line: ``(peer id hex, distance m)`` each."""
    fields = ["DIST", str(len(peers))]
    for k, (peer, distance) in enumerate(peers):
        fields += [f"AN{k}", peer, "0.00", "0.00", "0.00", f"{distance:.2f}"]
    if position is not None:
        fields += ["POS", *(f"{v:.2f}" for v in position), "90"]
    return ",".join(fields)


class LecParser:
    """Streaming decoder; ``feed(bytes, received_ns)`` returns new measurements."""

    def __init__(self) -> None:
        self.stats = ParserStats()
        self._lines = LineBuffer(self.stats)

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the end of a line."""
        return self._lines.buffered

    def feed(self, data: bytes, received_ns: int) -> list[RadioMeasurement]:
        out: list[RadioMeasurement] = []
        for raw in self._lines.feed(data):
            line = raw.strip()
            at = line.rfind("DIST,")
            if at < 0:
                if line and not line.startswith("POS,"):
                    self.stats.garbage_bytes += len(line) + 1  # the shell's prompt and echoes
                continue
            for _ in range(line.count("DIST,", 0, at)):  # lines cut off, the next one run into them
                self.stats.reject("cut_off")
            decoded = _dist(line[at:].split(","), received_ns)
            if decoded is None:
                self.stats.reject("malformed_dist")
                continue
            self.stats.good += 1
            out += decoded
        return out


def _dist(fields: list[str], received_ns: int) -> list[RadioMeasurement] | None:
    try:
        count = int(fields[1])
    except (IndexError, ValueError):
        return None
    if not 0 <= count <= 16 or len(fields) < 2 + 6 * count:
        return None
    out = []
    for k in range(count):
        label, peer, *numbers = fields[2 + 6 * k : 8 + 6 * k]
        if label != f"AN{k}" or not _HEX_ID.fullmatch(peer):
            return None
        try:
            *_anchor_xyz, distance = (float(v) for v in numbers)  # the peer's position is checked too
        except ValueError:
            return None
        if not (math.isfinite(distance) and 0.0 <= distance <= MAX_RANGE_M):
            return None
        out.append(RadioMeasurement(distance, math.nan, received_ns, tag=peer))
    rest = fields[2 + 6 * count :]
    if rest and not _position(rest):
        return None
    return out


def _position(fields: list[str]) -> bool:
    """``POS,x,y,z,quality`` and nothing after it."""
    if len(fields) != 5 or fields[0] != "POS":
        return False
    try:
        values = [float(v) for v in fields[1:]]
    except ValueError:
        return False
    return all(math.isfinite(v) for v in values)


__all__ = ["BAUD", "LecParser", "lec_line"]
