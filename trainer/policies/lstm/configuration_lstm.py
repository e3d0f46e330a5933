"""The LSTM's shape: one layer of 32 units over the window, a linear head on its last output."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LSTMConfig:
    """``(window, F)`` → LSTM(``hidden``) from a zero state → last hidden state → linear → ``(v, omega)``.

    The window (100 ticks = 2 s, the paper's) is set in :class:`trainer.config.TrainConfig`, because
    the dataset cuts it; the network itself runs over any length.
    """

    hidden: int = 32

    def __post_init__(self) -> None:
        if self.hidden < 1:
            raise ValueError(f"LSTMConfig.hidden must be >= 1, got {self.hidden}")
