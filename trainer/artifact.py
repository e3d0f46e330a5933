"""``ModelArtifact``: a trained model as plain arrays plus what is needed to feed it, without torch.

It is what training produces, what a checkpoint stores and what the runtime policy runs: the family and
its config, the named arrays, the input set and window, the normalization, and the dataset rules that
decide which observations are usable (the policy must apply the same ones).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from trainer.dataset import DatasetConfig
from trainer.normalization import Normalization
from trainer.policies import ModelConfig, ModelName, NumpyModel, numpy_model
from trainer.policies.base import Tensors


@dataclass(frozen=True, eq=False)
class ModelArtifact:
    model: ModelName
    config: ModelConfig
    tensors: Tensors
    dataset: DatasetConfig
    """Input set, window, and the usability rules the model was trained under."""
    normalization: Normalization

    @property
    def window(self) -> int:
        return self.dataset.window

    @property
    def n_features(self) -> int:
        return len(self.dataset.features)

    @cached_property
    def numpy(self) -> NumpyModel:
        return numpy_model(self.model, self.config, self.tensors, self.window, self.n_features)

    def predict(self, windows: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Raw feature windows ``(n, window, F)`` → ``(v, omega)`` in m/s and rad/s, unclipped."""
        x = np.asarray(windows, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (self.window, self.n_features):
            raise ValueError(
                f"expected windows of shape (n, {self.window}, {self.n_features}), got {x.shape}"
            )
        return self.normalization.y_inverse(self.numpy.predict(self.normalization.x(x)))


def mse(pred: npt.ArrayLike, target: npt.ArrayLike) -> dict[str, float]:
    """Mean squared error per output and averaged over both (the paper's Table I figure), original units."""
    err = (np.asarray(pred, dtype=np.float64) - np.asarray(target, dtype=np.float64)) ** 2
    if len(err) == 0:
        return {"mse": float("nan"), "mse_v": float("nan"), "mse_omega": float("nan")}
    per = err.mean(axis=0)
    return {"mse": float(per.mean()), "mse_v": float(per[0]), "mse_omega": float(per[1])}


__all__ = ["ModelArtifact", "mse"]
