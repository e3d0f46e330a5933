"""The review player's playhead: seeks coalesce into frames, playback follows the wall clock at the
chosen speed and stops at the end, stepping pauses, and a failing frame does not end the player."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from app.ui.review.player import Player
from tests.live_helpers import wait_until


class Frames:
    def __init__(self) -> None:
        self.rows: list[int] = []
        self.lock = threading.Lock()
        self.fail_next = False

    def __call__(self, row: int) -> None:
        if self.fail_next:
            self.fail_next = False
            raise RuntimeError("a frame that fails")
        with self.lock:
            self.rows.append(row)

    @property
    def last(self) -> int | None:
        with self.lock:
            return self.rows[-1] if self.rows else None


@pytest.fixture
def player() -> Iterator[tuple[Player, Frames]]:
    frames = Frames()
    player = Player(frames, fps=30.0)
    player.start()
    player.load(np.arange(10_000, dtype=np.float64) * 0.02)
    try:
        yield player, frames
    finally:
        player.close()


def test_a_burst_of_seeks_draws_the_last_one_and_few_frames(player: tuple[Player, Frames]) -> None:
    p, frames = player
    assert wait_until(lambda: frames.last == 0, 2.0)
    for row in range(1, 2001):
        p.seek_row(row)
    assert wait_until(lambda: frames.last == 2000, 2.0)
    assert len(frames.rows) < 100  # 2000 seeks, a frame per render interval
    p.seek_row(-5)
    assert wait_until(lambda: frames.last == 0, 2.0)
    p.seek_row(10**9)
    assert wait_until(lambda: frames.last == 9999, 2.0)


def test_playback_follows_the_wall_clock_times_the_speed_and_stops_at_the_end(
    player: tuple[Player, Frames],
) -> None:
    p, _ = player
    p.set_speed(4.0)
    p.play(True)
    started = time.monotonic()
    time.sleep(0.5)
    row, elapsed = p.row, time.monotonic() - started
    expected = elapsed * 4.0 / 0.02
    assert 0.6 * expected <= row <= 1.2 * expected + 10
    p.play(False)
    paused = p.row
    time.sleep(0.2)
    assert p.row == paused and not p.playing
    p.seek_row(9990)
    p.play(True)
    assert wait_until(lambda: not p.playing, 3.0) and p.row == 9999  # it stops on the last tick
    p.play(True)  # play at the end starts again
    assert wait_until(lambda: 0 < p.row < 9990, 3.0)
    p.step(1)
    assert not p.playing
    p.seek_row(500)
    p.step(-50)
    assert p.row == 450
    p.step(-1000)
    assert p.row == 0  # never before the first tick
    with pytest.raises(ValueError):
        p.set_speed(0.0)


def test_a_frame_that_fails_is_logged_and_the_next_one_is_drawn(player: tuple[Player, Frames]) -> None:
    p, frames = player
    assert wait_until(lambda: frames.last == 0, 2.0)
    frames.fail_next = True
    p.seek_row(10)
    time.sleep(0.2)
    p.seek_row(20)
    assert wait_until(lambda: frames.last == 20, 2.0)
    p.refresh()  # the same row again (labels or scene options changed)
    count = len(frames.rows)
    assert wait_until(lambda: len(frames.rows) == count + 1, 2.0) and frames.last == 20


def test_a_gap_in_the_recording_lasts_as_long_as_it_did() -> None:
    frames = Frames()
    player = Player(frames, fps=30.0)
    player.start()
    try:
        times = np.concatenate([np.arange(50) * 0.02, 11.0 + np.arange(50) * 0.02])  # 10 s lost between
        player.load(times)
        player.set_speed(8.0)
        player.play(True)
        time.sleep(0.6)  # 4.8 s of session time: inside the gap, still on its last tick before it
        assert player.row == 49 and player.playing
        assert wait_until(lambda: player.row >= 50, 2.0)  # after about 1.25 s in all
        player.seek_row(75)
        assert player.row == 75
    finally:
        player.close()
