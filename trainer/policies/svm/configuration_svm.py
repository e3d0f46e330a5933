"""The SVM: one RBF support-vector regressor per output (scikit-learn's ``SVR``), on normalized data.

Its cost is the number of support vectors: prediction is one kernel evaluation per support vector, and
the fit grows faster than linearly with the samples. Every sample whose residual exceeds ``epsilon``
becomes a support vector, so on noisy data a small ``epsilon`` makes nearly every sample one
(``shared/MEASURED.md``: epsilon 0.01, 30,000 samples → 25,348 support vectors, a 268 s fit, 10.6 ms per
prediction). Two bounds keep it usable at 50 Hz: at most ``max_train_samples`` samples are fitted
(taken evenly in time from a longer training part), which bounds the support vectors; and ``epsilon``
is given in *normalized* output units (the outputs have std 1), so 0.1 means "ignore errors under a
tenth of the command's spread" whatever the units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SVMConfig:
    C: float = 1.0
    epsilon: float = 0.1
    """Width of the error-insensitive tube, in normalized output units."""
    gamma: float | None = None
    """RBF kernel width; ``None`` is scikit-learn's ``"scale"``: ``1 / (D · var(X))`` of the fitted inputs."""
    max_train_samples: int = 5500
    tol: float = 1e-3
    cache_size_mb: float = 200.0

    def __post_init__(self) -> None:
        for name in ("C", "epsilon", "tol", "cache_size_mb"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SVMConfig.{name} must be a finite number >= 0, got {value!r}")
        if self.C <= 0:
            raise ValueError(f"SVMConfig.C must be > 0, got {self.C}")
        if self.gamma is not None and not (math.isfinite(self.gamma) and self.gamma > 0):
            raise ValueError(f"SVMConfig.gamma must be > 0 or None, got {self.gamma!r}")
        if self.max_train_samples < 1:
            raise ValueError(f"SVMConfig.max_train_samples must be >= 1, got {self.max_train_samples}")
