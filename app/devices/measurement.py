"""What a radio driver hands the loop: one measurement of one radio, stamped when it was received.

The formats differ (Nooploop binary frames, Qorvo text lines, Decawave CSV), the result does not:
a range (m), an angle of arrival (rad, positive to the radio's left, NaN when the device has none)
and the receive time. Which tag it measured is kept for devices that report several.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class RadioMeasurement:
    range_m: float
    aoa_rad: float = math.nan
    received_ns: int = 0
    """When the bytes that completed it arrived (``time.time_ns()`` on the host)."""
    tag: str = ""
    """The device's id of the measured tag, as text ("" when the format names none)."""

    @property
    def has_angle(self) -> bool:
        return math.isfinite(self.aoa_rad)


@dataclass
class ParserStats:
    """Counters every parser keeps: what it decoded, what it threw away, and why."""

    good: int = 0
    """Frames (or lines) decoded into at least one measurement, or valid but empty."""
    bad: int = 0
    """Frames or lines rejected: checksum, length, a value out of range, a malformed line."""
    garbage_bytes: int = 0
    """Bytes skipped while looking for the next frame start (noise, a frame cut off)."""
    missed: int = 0
    """Measurements the device itself reported as failed (a timeout: no range), in good frames."""
    reasons: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        self.bad += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1

    def as_dict(self) -> dict[str, object]:
        return {
            "good": self.good,
            "bad": self.bad,
            "garbage_bytes": self.garbage_bytes,
            "missed": self.missed,
            "reasons": dict(self.reasons),
        }


__all__ = ["ParserStats", "RadioMeasurement"]
