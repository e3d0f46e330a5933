"""Training as a task: sessions and a config in, a checkpoint directory out (reused when present).

The spec carries the sessions and the checkpoint as strings, so it pickles to any worker and names
its inputs the way a worker can reach them: a local path on one machine or a shared disk, or an
``s3://`` object or fleet prefix, fetched by the worker itself into its own cache
(:func:`app.fleet.remote.local_sessions`), so a cluster needs no shared disk for its inputs. A task
whose checkpoint is already written returns at once, so an interrupted study resumes.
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
        sessions: list[str | Path] = list(spec.sessions)
        if any(s.startswith("s3://") for s in spec.sessions):
            from app.fleet.remote import local_sessions

            sessions = list(local_sessions(spec.sessions))
        result = train(sessions, spec.config, threads=spec.threads)
        save_checkpoint(result, path, overwrite=True)
    return spec.checkpoint


__all__ = ["TrainSpec", "train_checkpoint"]
