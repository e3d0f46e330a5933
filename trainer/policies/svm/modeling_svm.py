"""Fitting the SVM with scikit-learn and exporting what its prediction needs as plain arrays."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from trainer.errors import TrainingCancelledError
from trainer.policies.base import F32, Tensors
from trainer.policies.svm.configuration_svm import SVMConfig


def even_subsample(n: int, limit: int) -> npt.NDArray[np.int64]:
    """At most ``limit`` indices of ``range(n)``, evenly spread (chronologically even when in time order)."""
    if n <= limit:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.round(np.linspace(0, n - 1, limit)).astype(np.int64))


def scale_gamma(x: F32) -> float:
    """scikit-learn's ``gamma="scale"``: ``1 / (n_features · var(X))``."""
    var = float(np.asarray(x, dtype=np.float64).var())
    return 1.0 / (x.shape[1] * var) if var > 0 else 1.0


def fit_svm(
    config: SVMConfig,
    x: F32,
    y: F32,
    weight: npt.NDArray[np.float64],
    *,
    on_output: Callable[[int, float], None] | None = None,
    cancel: threading.Event | None = None,
) -> tuple[Tensors, dict[str, object]]:
    """Fit one RBF ``SVR`` per output on normalized ``x`` (``(n, D)``) and ``y`` (``(n, 2)``).

    Returns the arrays for the checkpoint and facts about the fit (samples used, support vectors).
    ``on_output(k, seconds)`` is called after output ``k`` is fitted.
    """
    from sklearn.svm import SVR  # imported here: 1.2 s, and only training needs it

    keep = even_subsample(len(x), config.max_train_samples)
    xs = np.asarray(x[keep], dtype=np.float64)
    ys = np.asarray(y[keep], dtype=np.float64)
    ws = np.asarray(weight[keep], dtype=np.float64)
    gamma = config.gamma if config.gamma is not None else scale_gamma(xs.astype(np.float32))
    tensors: Tensors = {}
    intercepts: list[float] = []
    n_support: list[int] = []
    for k in (0, 1):
        if cancel is not None and cancel.is_set():
            raise TrainingCancelledError("training cancelled")
        started = time.perf_counter()
        svr = SVR(
            kernel="rbf",
            C=config.C,
            epsilon=config.epsilon,
            gamma=gamma,
            tol=config.tol,
            cache_size=config.cache_size_mb,
        )
        svr.fit(xs, ys[:, k], sample_weight=ws)
        tensors[f"sv.{k}"] = np.asarray(svr.support_vectors_, dtype=np.float64)
        tensors[f"dual.{k}"] = np.asarray(svr.dual_coef_[0], dtype=np.float64)
        intercepts.append(float(svr.intercept_[0]))
        n_support.append(len(svr.support_))
        if on_output is not None:
            on_output(k, time.perf_counter() - started)
    # float64, as libsvm computes: the numpy prediction then equals SVR.predict to ~1e-12
    tensors["intercept"] = np.asarray(intercepts, dtype=np.float64)
    tensors["gamma"] = np.asarray([gamma, gamma], dtype=np.float64)
    return tensors, {"n_fit": len(keep), "n_support": n_support, "gamma": gamma}
