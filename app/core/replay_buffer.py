"""The last 60 s of ticks, always kept, so a moment worth keeping is not lost when nobody pressed record.

:class:`TickRing` is a tick sink with a bounded deque (3,000 ticks at 50 Hz; appending is all the loop
thread does). :meth:`TickRing.save` writes what it holds as a normal session file, from another
thread, with the same writer as a recording: the result reads, trains and reviews like any session.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from pathlib import Path

from recorder.model import TICK_PERIOD_S, Tick
from recorder.writer import SessionWriter, WriterStats

RING_SECONDS = 60.0


class TickRing:
    def __init__(self, seconds: float = RING_SECONDS) -> None:
        if not seconds > 0:
            raise ValueError(f"seconds must be > 0, got {seconds}")
        self._ticks: deque[Tick] = deque(maxlen=round(seconds / TICK_PERIOD_S))

    def on_tick(self, tick: Tick) -> None:
        self._ticks.append(tick)  # deque.append is atomic: the loop never waits here

    def __len__(self) -> int:
        return len(self._ticks)

    def save(self, path: Path, metadata: Mapping[str, str]) -> WriterStats:
        """Write the buffered ticks to ``path`` (a new ``.mcap``); ``ValueError`` if there are none."""
        ticks = list(self._ticks.copy())  # deque.copy runs in C under the GIL: a consistent snapshot
        if not ticks:
            raise ValueError("no ticks yet: nothing to save")
        seconds = len(ticks) * TICK_PERIOD_S
        with SessionWriter(path, {**metadata, "saved_from": f"the last {seconds:.0f} s (ring buffer)"}) as w:
            for tick in ticks:
                w.write(tick)
        return w.close()


__all__ = ["RING_SECONDS", "TickRing"]
