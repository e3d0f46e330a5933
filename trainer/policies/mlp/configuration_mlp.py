"""The MLP's shape: one hidden layer, as in the paper ("a single-layer MLP ... with 32 units")."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Activation = Literal["relu", "tanh"]


@dataclass(frozen=True)
class MLPConfig:
    """``window × F`` inputs (the window flattened, oldest tick first) → ``hidden`` → ``(v, omega)``.

    The paper does not name the activation; ReLU is the common default (and scikit-learn's).
    """

    hidden: int = 32
    activation: Activation = "relu"

    def __post_init__(self) -> None:
        if self.hidden < 1:
            raise ValueError(f"MLPConfig.hidden must be >= 1, got {self.hidden}")
        if self.activation not in ("relu", "tanh"):
            raise ValueError(f"MLPConfig.activation must be relu or tanh, got {self.activation!r}")
