"""The loop's ``UwbSource`` over two serial radios: each tick, each radio's newest measurement with
its age (host receive time to now), exactly the shape the simulator's source gives.

A radio that has sent nothing yet reads invalid with an infinite age; one whose port went away keeps
its last measurement, getting older every tick, so the safety layer's freshness limit (0.15 s) makes
it stale and a driving controller stops; an operator driving by eye is only warned.
"""

from __future__ import annotations

import math
import time

from app.devices.serial_radio import RadioPortConfig, SerialRadio
from recorder.model import INVALID_READING, Observation, UwbReading


class SerialUwbSource:
    def __init__(self, radios: tuple[RadioPortConfig, RadioPortConfig]) -> None:
        self.radios = (SerialRadio(radios[0]), SerialRadio(radios[1]))
        for radio in self.radios:
            radio.start()

    def read(self, now_s: float) -> Observation:
        """Ages are measured on the monotonic clock (a wall clock set back by NTP must not make an old
        reading look fresh); the stamps recorded are the wall-clock receive times."""
        now_ns = time.monotonic_ns()
        readings = []
        for radio in self.radios:
            latest = radio.latest()
            if latest is None:
                readings.append(INVALID_READING)
                continue
            measurement, arrived_ns = latest
            readings.append(
                UwbReading(
                    range_m=measurement.range_m,
                    aoa_rad=measurement.aoa_rad,
                    range_valid=True,
                    aoa_valid=math.isfinite(measurement.aoa_rad),
                    age_s=max(now_ns - arrived_ns, 0) / 1e9,
                    stamp_ns=measurement.received_ns,
                )
            )
        return Observation((readings[0], readings[1]), time.time_ns())

    def close(self) -> None:
        for radio in self.radios:
            radio.close()


__all__ = ["SerialUwbSource"]
