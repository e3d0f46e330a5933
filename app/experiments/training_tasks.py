"""Training as a task: sessions and a config in, a checkpoint directory out (reused when present).

The spec carries the sessions and the checkpoint as strings, so it pickles to any worker and names
its inputs the way a worker can reach them: a local path on one machine or a shared disk, and (once
:mod:`recorder` reads ``s3://`` sessions, docs/fleet.md) an object-store path. A task whose checkpoint
is already written returns at once, so an interrupted study resumes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from trainer.config import TrainConfig


@dataclass(frozen=True)
class TrainSpec:
    """Train ``config`` on ``sessions`` and save the checkpoint directory ``checkpoint``."""

    sessions: tuple[str, ...]
    checkpoint: str
    config: TrainConfig
    threads: int | None = None
    """Torch threads for the fit (``trainer.train.train``'s ``threads``); ``None``: its default."""


def train_checkpoint(spec: TrainSpec) -> str:
    """Train and save ``spec.checkpoint`` unless it already holds a checkpoint; return its path."""
    from trainer.checkpoint import save_checkpoint
    from trainer.train import train

    path = Path(spec.checkpoint)
    if not (path / "checkpoint.json").exists():
        # s3 hook: train() reads the sessions with recorder.reader.read_session (trainer.dataset)
        result = train(list(spec.sessions), spec.config, threads=spec.threads)
        save_checkpoint(result, path, overwrite=True)
    return spec.checkpoint


__all__ = ["TrainSpec", "train_checkpoint"]
