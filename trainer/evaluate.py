"""Offline metrics: how well a checkpoint predicts the human's commands in recorded sessions.

Table I's figure for any checkpoint on any sessions: the pairs are selected and windowed under the
checkpoint's own dataset rules (the same input set, window, validity and hold), predicted with the
same numpy inference the runtime policy uses, and scored in the original units of ``(v, omega)``.
Use sessions the model was not trained on (or the test part's time) for an honest figure.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from trainer.artifact import mse
from trainer.checkpoint import Checkpoint, load_checkpoint
from trainer.dataset import build_dataset


def evaluate_offline(
    checkpoint: Checkpoint | str | os.PathLike[str], sessions: Sequence[str | os.PathLike[str]]
) -> dict[str, Any]:
    """``{mse, mse_v, mse_omega, n, mean_predictor_mse}`` of ``checkpoint`` over the pairs of ``sessions``.

    ``mean_predictor_mse`` answers every pair with the mean command of the checkpoint's training
    data (its normalization's output mean, mirrored copies included): the "learned nothing" figure.
    """
    ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
    art = ckpt.artifact
    dataset = build_dataset(sessions, art.dataset)
    idx = np.arange(len(dataset))
    pred = np.empty((len(idx), 2))
    for lo in range(0, len(idx), 4096):  # bounded memory for long sessions
        part = idx[lo : lo + 4096]
        pred[lo : lo + 4096] = art.predict(dataset.windows(part))
    out: dict[str, Any] = dict(mse(pred, dataset.target))
    out["n"] = len(idx)
    mean = np.broadcast_to(np.asarray(art.normalization.y_mean), (len(idx), 2))
    out["mean_predictor_mse"] = mse(mean, dataset.target)["mse"]
    return out


__all__ = ["evaluate_offline"]
