"""Training progress: a plain callable that gets one :class:`Progress` per epoch.

The trainer knows nothing about terminals or web pages. A CLI renders the events with tqdm on stderr
(:func:`tqdm_progress`), a UI forwards them to the browser; both are just a function of one argument.
For the SVM, an "epoch" is one fitted output (2 in all).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class Progress:
    epoch: int
    """1-based."""
    max_epochs: int
    """Upper bound: early stopping may end sooner."""
    loss: float | None
    """Training loss of the epoch (normalized units); ``None`` for the SVM, which has no epochs."""
    val_loss: float | None
    """Validation loss (normalized units); ``None`` without a validation part."""
    elapsed_s: float
    eta_s: float
    """Seconds left if every remaining epoch runs (an upper bound under early stopping)."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


ProgressCallback = Callable[[Progress], None]


class TqdmProgress:
    """A tqdm bar on stderr over epochs, showing the losses; call :meth:`close` when training ends."""

    def __init__(self, description: str = "training") -> None:
        self._description = description
        self._bar: Any = None

    def __call__(self, event: Progress) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=event.max_epochs, desc=self._description, unit="epoch", leave=False)
        self._bar.n = event.epoch
        shown = {"loss": f"{event.loss:.4f}"} if event.loss is not None else {}
        if event.val_loss is not None:
            shown["val"] = f"{event.val_loss:.4f}"
        self._bar.set_postfix(shown, refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def tqdm_progress(description: str = "training") -> TqdmProgress:
    return TqdmProgress(description)


__all__ = ["Progress", "ProgressCallback", "TqdmProgress", "tqdm_progress"]
