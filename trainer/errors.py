"""The trainer's exceptions: one per thing that can be wrong, each naming the file and the cause.

The person who meets them is usually at a laptop with a folder of recordings or checkpoints, so the
message says which file and what to do, not only which line of code gave up.
"""

from __future__ import annotations

import os


class TrainerError(Exception):
    """Base class of everything the trainer raises on purpose."""


class DatasetError(TrainerError):
    """Sessions could not be turned into training pairs. ``path`` is the file (empty for "all of them")."""

    def __init__(self, path: str | os.PathLike[str], cause: str) -> None:
        self.path = os.fspath(path)
        self.cause = cause
        super().__init__(f"{self.path}: {cause}" if self.path else cause)


class CheckpointError(TrainerError):
    """A checkpoint directory is missing, corrupt, foreign or does not match its own description."""

    def __init__(self, path: str | os.PathLike[str], cause: str) -> None:
        self.path = os.fspath(path)
        self.cause = cause
        super().__init__(f"{self.path}: {cause}")


class TrainingCancelledError(TrainerError):
    """Training stopped because its cancel flag was set; nothing was returned or saved."""


__all__ = ["CheckpointError", "DatasetError", "TrainerError", "TrainingCancelledError"]
