"""The SVR's prediction in numpy from its support vectors: no scikit-learn at run time.

For each output ``k``: ``y_k(x) = Σ_i dual_k[i] · exp(-gamma_k · ||sv_k[i] - x||²) + intercept_k``, the
formula libsvm evaluates (``tests/test_trainer_svm.py`` checks it against ``SVR.predict`` to 1e-6).
"""

from __future__ import annotations

import numpy as np

from trainer.policies.base import F32, F64, Tensors, WindowStepper
from trainer.policies.svm.configuration_svm import SVMConfig

_CHUNK = 512


def svm_shapes(tensors: Tensors, n_inputs: int) -> dict[str, tuple[int, ...]]:
    """Expected shapes; the number of support vectors is whatever the fit kept, per output."""
    shapes: dict[str, tuple[int, ...]] = {"intercept": (2,), "gamma": (2,)}
    for k in (0, 1):
        sv = tensors.get(f"sv.{k}")
        n_sv = int(sv.shape[0]) if sv is not None and sv.ndim == 2 else 0
        shapes[f"sv.{k}"] = (n_sv, n_inputs)
        shapes[f"dual.{k}"] = (n_sv,)
    return shapes


class NumpySVM:
    def __init__(self, config: SVMConfig, tensors: Tensors, window: int, n_features: int) -> None:
        self.config = config
        self.window = window
        self.n_features = n_features
        self._sv = [tensors[f"sv.{k}"].astype(np.float64) for k in (0, 1)]
        self._sv_sq = [np.einsum("ij,ij->i", sv, sv) for sv in self._sv]
        self._dual = [tensors[f"dual.{k}"].astype(np.float64) for k in (0, 1)]
        self._intercept = tensors["intercept"].astype(np.float64)
        self._gamma = tensors["gamma"].astype(np.float64)

    @property
    def n_support(self) -> tuple[int, int]:
        return (len(self._sv[0]), len(self._sv[1]))

    def predict(self, windows: F32) -> F64:
        x = np.asarray(windows, dtype=np.float64).reshape(len(windows), -1)
        out = np.empty((len(x), 2))
        for lo in range(0, len(x), _CHUNK):  # chunks keep the (samples × support vectors) matrix small
            part = x[lo : lo + _CHUNK]
            x_sq = np.einsum("ij,ij->i", part, part)
            for k in (0, 1):
                d2 = np.maximum(x_sq[:, None] + self._sv_sq[k][None, :] - 2.0 * (part @ self._sv[k].T), 0.0)
                out[lo : lo + _CHUNK, k] = np.exp(-self._gamma[k] * d2) @ self._dual[k] + self._intercept[k]
        return out

    def stepper(self) -> WindowStepper:
        return WindowStepper(self, self.n_features)
