"""Per-feature and per-output standardisation, fitted on the training part only and stored with the model.

Ranges are metres around 2, angles radians around 0, ``v`` around 0.8 m/s and ``omega`` around 0: on
their raw scales one input would dominate the first layer and one output the loss. Each is shifted and
scaled to mean 0, std 1 with statistics of the *training* pairs only (test and validation pairs must
not inform the model in any way), and the same numbers are applied at run time, so they live in the
checkpoint. A feature that never varies in the training data gets std 1 (it carries no information,
and dividing by ~0 would blow up the first different value the policy meets).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
_MIN_STD = 1e-6


@dataclass(frozen=True)
class Normalization:
    """``x_norm = (x - x_mean) / x_std`` per feature; ``y = y_norm * y_std + y_mean`` per output."""

    x_mean: tuple[float, ...]
    x_std: tuple[float, ...]
    y_mean: tuple[float, ...]
    y_std: tuple[float, ...]

    @classmethod
    def fit(cls, x: npt.ArrayLike, y: npt.ArrayLike) -> Normalization:
        """Statistics of feature vectors ``x`` (``(n, F)``, or windows ``(n, W, F)``) and outputs ``y``."""
        xa = np.asarray(x, dtype=np.float64)
        xa = xa.reshape(-1, xa.shape[-1])
        ya = np.asarray(y, dtype=np.float64)
        if len(xa) == 0 or len(ya) == 0:
            raise ValueError("cannot fit a normalization on no samples")
        return cls(
            x_mean=_floats(xa.mean(axis=0)),
            x_std=_floats(_safe_std(xa)),
            y_mean=_floats(ya.mean(axis=0)),
            y_std=_floats(_safe_std(ya)),
        )

    def x(self, x: npt.ArrayLike) -> F32:
        """Normalize features (last axis)."""
        xa = np.asarray(x, dtype=np.float32)
        return ((xa - np.asarray(self.x_mean, np.float32)) / np.asarray(self.x_std, np.float32)).astype(
            np.float32
        )

    def y(self, y: npt.ArrayLike) -> F32:
        """Normalize outputs (last axis)."""
        ya = np.asarray(y, dtype=np.float32)
        return ((ya - np.asarray(self.y_mean, np.float32)) / np.asarray(self.y_std, np.float32)).astype(
            np.float32
        )

    def y_inverse(self, y_norm: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Outputs back in their original units (m/s, rad/s)."""
        ya = np.asarray(y_norm, dtype=np.float64)
        out: npt.NDArray[np.float64] = ya * np.asarray(self.y_std) + np.asarray(self.y_mean)
        return out

    def as_dict(self) -> dict[str, list[float]]:
        return {k: list(getattr(self, k)) for k in ("x_mean", "x_std", "y_mean", "y_std")}

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Sequence[float]], n_features: int, n_outputs: int = 2
    ) -> Normalization:
        """Rebuild from :meth:`as_dict`; ``ValueError`` when a key is missing or has the wrong length."""
        sizes = {"x_mean": n_features, "x_std": n_features, "y_mean": n_outputs, "y_std": n_outputs}
        values: dict[str, tuple[float, ...]] = {}
        for key, size in sizes.items():
            raw = data.get(key)
            if not isinstance(raw, list | tuple) or len(raw) != size:
                raise ValueError(f"normalization.{key} must be a list of {size} numbers, got {raw!r}")
            arr = np.asarray(raw, dtype=np.float64)
            if not np.isfinite(arr).all() or (key.endswith("std") and (arr <= 0).any()):
                raise ValueError(f"normalization.{key} must be finite (std > 0), got {raw!r}")
            values[key] = _floats(arr)
        return cls(**values)


def _safe_std(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    std = a.std(axis=0)
    return np.where(std > _MIN_STD, std, 1.0)


def _floats(a: npt.NDArray[np.float64]) -> tuple[float, ...]:
    return tuple(float(v) for v in a)


__all__ = ["Normalization"]
