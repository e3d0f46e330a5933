"""Shared fixtures: writing a synthetic session to a real file in ``tmp_path``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from recorder.model import Tick
from recorder.synthetic import synthetic_ticks
from recorder.writer import SessionWriter

WriteSession = Callable[..., tuple[Path, list[Tick]]]


@pytest.fixture
def write_session(tmp_path: Path) -> WriteSession:
    """``write_session(n=500, name="s.mcap", seed=0, **writer_kwargs) -> (path, ticks)``."""

    def write(n: int = 500, name: str = "s.mcap", seed: int = 0, **kwargs: object) -> tuple[Path, list[Tick]]:
        path = tmp_path / name
        ticks = list(synthetic_ticks(n, seed=seed))
        with SessionWriter(path, {"session_name": name, "scenario": "synthetic"}, **kwargs) as writer:  # type: ignore[arg-type]
            for tick in ticks:
                writer.write(tick)
        return path, ticks

    return write


def write_crashed(source: Path, target: Path, fraction: float = 0.5, age_s: float = 120.0) -> Path:
    """What a crash leaves: the first ``fraction`` of ``source`` (no footer), last written ``age_s`` ago
    (a file without its end that changed in the last seconds is a recording still in progress)."""
    import os
    import time

    whole = source.read_bytes()
    target.write_bytes(whole[: int(len(whole) * fraction)])
    then = time.time() - age_s
    os.utime(target, (then, then))
    return target
