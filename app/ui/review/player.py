"""The playhead: where the review is, whether it plays, how fast, and the thread that renders it.

Seeks come from anywhere (the slider, a plot click on the gateway's thread, an event button, a
label); they only record the wanted position. One render thread shows the tick at the latest wanted
position at most ``fps`` times a second, so a fast scrub costs one frame per interval whatever the
input rate. The position is a time on the session's clock, not a row: playback advances it by the
wall time that really passed (times the speed), so a slow frame makes the next one jump instead of
the replay drifting behind, and a gap in the recording (skipped ticks, a lost chunk) lasts as long as
it did.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


class Player:
    """Playhead state (thread-safe) and its render thread. ``render(row)`` runs on that thread."""

    def __init__(self, render: Callable[[int], None], *, fps: float = 30.0) -> None:
        self._render = render
        self.fps = fps
        self._lock = threading.Lock()
        self._times: npt.NDArray[np.float64] = np.zeros(0)
        self._rows = 0
        self._position = 0.0
        """Seconds on the session's clock (``times``)."""
        self._shown = -1
        self.playing = False
        self.speed = 1.0
        self.frames = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def load(self, times: npt.NDArray[np.float64]) -> None:
        """A new session: its ticks' times (seconds, ascending); the playhead goes to the first."""
        with self._lock:
            self._times = np.asarray(times, dtype=np.float64)
            self._rows = len(self._times)
            self._position = float(self._times[0]) if self._rows else 0.0
            self._shown = -1
            self.playing = False
        self._wake.set()

    @property
    def row(self) -> int:
        with self._lock:
            return self._row()

    def _row(self) -> int:
        if not self._rows:
            return 0
        row = int(np.searchsorted(self._times, self._position, side="right")) - 1
        return min(max(row, 0), self._rows - 1)

    @property
    def rows(self) -> int:
        return self._rows

    def seek_row(self, row: int) -> None:
        with self._lock:
            if self._rows:
                self._position = float(self._times[min(max(int(row), 0), self._rows - 1)])
        self._wake.set()

    def step(self, ticks: int) -> None:
        """Move by ``ticks`` (negative: back) and pause, as a frame-by-frame look wants."""
        with self._lock:
            self.playing = False
            row = self._row()
        self.seek_row(row + ticks)

    def play(self, playing: bool) -> None:
        with self._lock:
            if playing and self._rows and self._row() >= self._rows - 1:
                self._position = float(self._times[0])  # play at the end starts again
            self.playing = playing and self._rows > 0
        self._wake.set()

    def set_speed(self, speed: float) -> None:
        if speed <= 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.speed = speed

    def refresh(self) -> None:
        """Render the current row again (the scene's options or the session's labels changed)."""
        with self._lock:
            self._shown = -1
        self._wake.set()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="followme-review-player", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _advance(self, elapsed_s: float) -> int | None:
        """The row to show now, or ``None`` when nothing changed."""
        with self._lock:
            if self.playing and self._rows:
                self._position += elapsed_s * self.speed
                if self._position >= self._times[-1]:
                    self._position = float(self._times[-1])
                    self.playing = False
            row = self._row()
            if row == self._shown or not self._rows:
                return None
            self._shown = row
            return row

    def _run(self) -> None:
        interval = 1.0 / self.fps
        last = time.monotonic()
        was_playing = False
        while not self._stop.is_set():
            if not self.playing:
                self._wake.wait(0.5)
            self._wake.clear()
            now = time.monotonic()
            row = self._advance(now - last if was_playing else 0.0)
            last, was_playing = now, self.playing
            if row is not None:
                try:
                    self._render(row)
                    self.frames += 1
                except Exception:  # one bad frame must not end the review
                    log.exception("review frame failed")
            spare = interval - (time.monotonic() - now)
            if spare > 0:
                time.sleep(spare)


__all__ = ["SPEEDS", "Player"]
