"""Segments: the runs of consecutive, usable ticks that windows are cut from.

The dataset (:mod:`trainer.dataset`) and the runtime policy (:mod:`trainer.policy`) apply the same
rules, so a model is trained on exactly the windows it will see:

* a **gap** ends a segment: a tick whose index is not the previous one plus 1, or whose stamp is not
  0 < step <= ``gap_factor`` tick periods after the previous one (the loop skipped ticks, the
  recording paused);
* a run of **more than** ``hold_ticks`` **unusable** observations ends it too; a shorter run stays
  inside with the last usable feature vector held over it (a short dropout should not cost the next
  two seconds of windows, and the policy holds the same way);
* a segment starts at its first usable tick.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from recorder.model import TICK_PERIOD_S

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


def continuity_breaks(stamp_ns: I64, index: I64, gap_factor: float) -> BoolArray:
    """``breaks[i]``: tick ``i`` does not directly follow tick ``i - 1`` (always ``True`` for tick 0)."""
    breaks = np.ones(len(stamp_ns), dtype=bool)
    if len(stamp_ns) > 1:
        step = np.diff(stamp_ns)
        limit = gap_factor * TICK_PERIOD_S * 1e9
        breaks[1:] = (np.diff(index) != 1) | (step <= 0) | (step > limit)
    return breaks


def segment_features(usable: BoolArray, breaks: BoolArray, raw: F64, hold_ticks: int) -> tuple[F32, I64]:
    """Every tick's segment start (-1: in none) and feature vector (held over short unusable runs).

    ``usable`` and ``breaks`` are per tick (:func:`trainer.features.usable_mask`,
    :func:`continuity_breaks`), ``raw`` the raw features ``(ticks, F)``. Ticks in no segment get NaN.
    """
    features = np.full(raw.shape, np.nan, dtype=np.float32)
    start = np.full(len(usable), -1, dtype=np.int64)
    current = -1  # first row of the open segment, -1 when none is open
    last = -1  # last usable row
    run = 0  # unusable ticks since then
    for i, (ok, cut) in enumerate(zip(usable.tolist(), breaks.tolist(), strict=True)):
        if cut:
            current, run = -1, 0
        if ok:
            if current < 0:
                current = i
            last, run = i, 0
            start[i] = current
            features[i] = raw[i]
        elif current >= 0:
            run += 1
            if run <= hold_ticks:
                start[i] = current
                features[i] = features[last]
            else:
                current = -1
    return features, start


__all__ = ["continuity_breaks", "segment_features"]
