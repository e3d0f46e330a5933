"""What every model family provides at run time: numpy inference over windows, and a 50 Hz stepper.

Training uses torch (MLP, LSTM) or scikit-learn (SVM); running a policy uses neither. A checkpoint holds
plain arrays, and each family has a small numpy implementation of its forward pass that reads them:
``predict`` over a batch of windows (offline metrics, the train/test MSE), and a :class:`Stepper` that
takes one normalized feature vector per tick and returns the normalized ``(v, omega)`` the batch
forward would give for the window ending at that tick. Keeping torch out of the loop process means its
thread pool never competes with the 50 Hz loop, and loading a policy costs milliseconds, not the 1.8 s
of ``import torch``.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
Tensors = dict[str, npt.NDArray[Any]]
"""Named arrays as stored in ``model.safetensors`` (float32 for the networks, float64 for the SVM)."""


class Stepper(Protocol):
    """Consumes one normalized feature vector per tick; the first call after :meth:`reset` pads."""

    def reset(self) -> None: ...

    def step(self, x: F32) -> F64: ...


class NumpyModel(Protocol):
    window: int

    def predict(self, windows: F32) -> F64:
        """``(n, window, F)`` normalized windows → ``(n, 2)`` normalized outputs."""
        ...

    def stepper(self) -> Stepper: ...


class WindowStepper:
    """A ring buffer of the last ``window`` feature vectors in front of a model's batch ``predict``.

    After :meth:`reset` the first vector fills the whole buffer (the same padding the dataset applies
    at the start of a segment), so the output equals ``predict`` over the dataset's window. Used by the
    MLP and SVM, whose forward pass is cheap enough to run on the whole window every tick.
    """

    def __init__(self, model: NumpyModel, n_features: int) -> None:
        self._model = model
        self._buffer = np.zeros((1, model.window, n_features), dtype=np.float32)
        self._started = False

    def reset(self) -> None:
        self._started = False

    def step(self, x: F32) -> F64:
        buf = self._buffer
        if not self._started:
            buf[0, :] = x
            self._started = True
        elif buf.shape[1] > 1:
            buf[0, :-1] = buf[0, 1:]
            buf[0, -1] = x
        else:
            buf[0, 0] = x
        out: F64 = self._model.predict(buf)[0]
        return out


__all__ = ["F32", "F64", "NumpyModel", "Stepper", "Tensors", "WindowStepper"]
