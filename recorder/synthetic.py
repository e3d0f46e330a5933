"""Synthetic ticks: plausible, reproducible sessions for tests, benchmarks and format demos.

They are not a simulation (``app.sim`` is); they exercise every part of the format: invalid readings
(NaN with the flag down), ticks with and without an operator command, a controller or ground truth,
events, and every mode, so a round trip over them covers each code path of writer and reader.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator

from recorder.model import (
    TICK_PERIOD_S,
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

DEFAULT_START_NS = 1_700_000_000_000_000_000
"""14 Nov 2023, a fixed epoch so synthetic files are byte-for-byte reproducible apart from ``created``."""


def synthetic_ticks(
    count: int,
    *,
    seed: int = 0,
    start_ns: int = DEFAULT_START_NS,
    period_s: float = TICK_PERIOD_S,
    start_index: int = 0,
) -> Iterator[Tick]:
    """Yield ``count`` ticks at ``period_s`` from ``start_ns``: a leader walking a wavy path ahead.

    About 5 % of readings are invalid, the mode changes every ~20 s, the operator command is absent in
    autonomous mode's calm stretches, ground truth is present on most ticks, events are sprinkled in.
    """
    rng = random.Random(seed)
    period_ns = round(period_s * 1e9)
    modes = list(Mode)
    mode = Mode.MANUAL
    for k in range(count):
        i = start_index + k
        t = i * period_s
        stamp = start_ns + i * period_ns
        events: list[Event] = []
        if k == 0:
            events.append(Event(EventKind.SESSION_START, "synthetic", stamp))
        if k > 0 and rng.random() < 1 / 1000:
            mode = modes[rng.randrange(len(modes))]
            events.append(Event(EventKind.MODE_CHANGE, mode.name.lower(), stamp))
        if rng.random() < 1 / 500:
            events.append(Event(EventKind.NOTE, f"note at tick {i}", stamp))
        radios = tuple(_reading(rng, t, radio, stamp) for radio in (0, 1))
        human = Command(0.8 + 0.2 * math.sin(t), 0.3 * math.sin(0.5 * t)) if rng.random() > 0.1 else None
        controller = Command(rng.uniform(0, 1.2), rng.uniform(-1, 1)) if mode is not Mode.MANUAL else None
        flags = TickFlag.NONE
        if rng.random() < 0.02:
            flags |= TickFlag.STALE_UWB | TickFlag.HOLDING
        if mode is Mode.AUTONOMOUS and rng.random() < 0.01:
            flags |= TickFlag.INTERVENTION
        applied = human if (mode.human_drives and human is not None) else (controller or Command())
        truth = None
        if rng.random() > 0.05:
            leader = Pose2D(0.9 * t, math.sin(0.2 * t), math.atan2(0.2 * math.cos(0.2 * t), 0.9))
            chair = Pose2D(0.9 * t - 1.8, math.sin(0.2 * (t - 2)), rng.uniform(-math.pi, math.pi))
            truth = GroundTruth(leader, chair)
        yield Tick(
            index=i,
            stamp_ns=stamp,
            mode=mode,
            observation=Observation((radios[0], radios[1]), stamp),
            applied=applied,
            human=human,
            human_age_s=rng.uniform(0, 0.1) if human is not None else math.inf,
            controller=controller,
            flags=flags,
            lateness_s=abs(rng.gauss(0, 0.0005)),
            truth=truth,
            events=tuple(events),
        )


def _reading(rng: random.Random, t: float, radio: int, stamp_ns: int) -> UwbReading:
    if rng.random() < 0.05:
        return UwbReading(stamp_ns=stamp_ns - 500_000_000, age_s=0.5 + rng.random())
    aoa_valid = rng.random() > 0.03
    return UwbReading(
        range_m=1.8 + 0.3 * math.sin(0.3 * t + radio) + rng.gauss(0, 0.05),
        aoa_rad=(0.2 * math.sin(0.2 * t) + (0.1 if radio else -0.1) + rng.gauss(0, 0.02))
        if aoa_valid
        else math.nan,
        range_valid=True,
        aoa_valid=aoa_valid,
        age_s=rng.uniform(0, 0.04),
        stamp_ns=stamp_ns - rng.randrange(0, 40_000_000),
    )


__all__ = ["DEFAULT_START_NS", "synthetic_ticks"]
