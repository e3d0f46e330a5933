"""Train / test splits that do not leak: chronological, with a gap of one window between the parts.

Consecutive ticks at 50 Hz are nearly the same sample, and two LSTM windows that end a few ticks apart
share almost all of their 100 ticks. A random split then puts near-copies of every test window in the
training set, and the test error measures memory, not generalisation (``tests/test_trainer_split.py``
shows it: under a random split nearly every test window shares ticks with a training window).

So the default split is chronological, per session: each session's pairs in time order are cut into
``blocks`` equal blocks (1 by default: the whole session), and the last ``test_fraction`` of each block
is the test part. Training pairs whose window could share a tick with a test pair's window (their rows
less than ``window`` apart) go to neither part: the gap. The validation part used for early stopping
is cut the same way from the end of the training time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from trainer.dataset import Dataset

I64 = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Split:
    """Pair indices of each part; ``gap`` holds the pairs left out to keep the parts apart."""

    train: I64
    test: I64
    gap: I64


def chronological_split(
    dataset: Dataset,
    test_fraction: float,
    *,
    blocks: int = 1,
    within: npt.ArrayLike | None = None,
    gap_ticks: int | None = None,
) -> Split:
    """Split the pairs ``within`` (all by default) into train, test and gap, per session, by time.

    ``gap_ticks`` defaults to the window length: train and test pairs closer than that (in ticks of
    the same session) cannot both be kept, so no test window shares a tick with a training window.
    """
    if not 0.0 <= test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in [0, 1), got {test_fraction}")
    if blocks < 1:
        raise ValueError(f"blocks must be >= 1, got {blocks}")
    pool = np.arange(len(dataset)) if within is None else np.asarray(within, dtype=np.int64)
    gap = dataset.config.window if gap_ticks is None else gap_ticks
    train: list[I64] = []
    test: list[I64] = []
    dropped: list[I64] = []
    for s in np.unique(dataset.session[pool]):
        mine = pool[dataset.session[pool] == s]
        mine = mine[np.argsort(dataset.row[mine], kind="stable")]
        is_test = np.zeros(len(mine), dtype=bool)
        for block in np.array_split(np.arange(len(mine)), blocks):
            n_test = math.ceil(test_fraction * len(block)) if test_fraction > 0 else 0
            if n_test:
                is_test[block[len(block) - n_test :]] = True
        rows = dataset.row[mine]
        test_rows = rows[is_test]
        near = np.zeros(len(mine), dtype=bool)
        if len(test_rows) and gap > 0:
            # distance from each pair to the nearest test pair, in ticks of this session
            pos = np.searchsorted(test_rows, rows)
            before = np.abs(rows - test_rows[np.clip(pos - 1, 0, len(test_rows) - 1)])
            after = np.abs(test_rows[np.clip(pos, 0, len(test_rows) - 1)] - rows)
            near = np.minimum(before, after) < gap
        train.append(mine[~is_test & ~near])
        test.append(mine[is_test])
        dropped.append(mine[~is_test & near])
    return Split(_cat(train), _cat(test), _cat(dropped))


def random_split(
    dataset: Dataset, test_fraction: float, seed: int, within: npt.ArrayLike | None = None
) -> Split:
    """A shuffled split, for comparison only: with overlapping windows it leaks (see the module doc)."""
    pool = np.arange(len(dataset)) if within is None else np.asarray(within, dtype=np.int64)
    order = np.random.default_rng(seed).permutation(pool)
    n_test = math.ceil(test_fraction * len(order)) if test_fraction > 0 else 0
    return Split(np.sort(order[n_test:]), np.sort(order[:n_test]), np.empty(0, np.int64))


def shared_tick_count(dataset: Dataset, a: npt.ArrayLike, b: npt.ArrayLike) -> int:
    """How many windows of the pairs ``b`` share at least one tick with some window of the pairs ``a``."""
    ia = np.asarray(a, dtype=np.int64)
    ib = np.asarray(b, dtype=np.int64)
    rows_a = dataset.window_rows(ia)
    rows_b = dataset.window_rows(ib)
    count = 0
    for s in np.unique(dataset.session[ib]):
        seen = np.unique(rows_a[dataset.session[ia] == s])
        mine = rows_b[dataset.session[ib] == s]
        count += int(np.isin(mine, seen).any(axis=1).sum())
    return count


def _cat(parts: list[I64]) -> I64:
    return np.sort(np.concatenate(parts)).astype(np.int64) if parts else np.empty(0, np.int64)


__all__ = ["Split", "chronological_split", "random_split", "shared_tick_count"]
