"""The MLP's forward pass in numpy, from the checkpoint's arrays: ``W2 · act(W1 · x + b1) + b2``."""

from __future__ import annotations

import numpy as np

from trainer.policies.base import F32, F64, Tensors, WindowStepper
from trainer.policies.mlp.configuration_mlp import MLPConfig


def mlp_shapes(config: MLPConfig, n_inputs: int) -> dict[str, tuple[int, ...]]:
    """The arrays a checkpoint of this MLP holds and their shapes (``n_inputs`` = window × features)."""
    h = config.hidden
    return {"fc1.weight": (h, n_inputs), "fc1.bias": (h,), "fc2.weight": (2, h), "fc2.bias": (2,)}


class NumpyMLP:
    def __init__(self, config: MLPConfig, tensors: Tensors, window: int, n_features: int) -> None:
        self.config = config
        self.window = window
        self.n_features = n_features
        self._w1t = np.ascontiguousarray(tensors["fc1.weight"].T)
        self._b1 = tensors["fc1.bias"]
        self._w2t = np.ascontiguousarray(tensors["fc2.weight"].T)
        self._b2 = tensors["fc2.bias"]

    def predict(self, windows: F32) -> F64:
        x = np.asarray(windows, dtype=np.float32).reshape(len(windows), -1)
        h = x @ self._w1t + self._b1
        h = np.maximum(h, 0.0) if self.config.activation == "relu" else np.tanh(h)
        out: F64 = (h @ self._w2t + self._b2).astype(np.float64)
        return out

    def stepper(self) -> WindowStepper:
        return WindowStepper(self, self.n_features)
