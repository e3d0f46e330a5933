"""Which ticks of a session become training pairs, labelled with whose command, and why others do not.

A pair is a tick whose command is a label worth imitating:

- **demonstration** (:data:`DEMO`): a ``manual`` or ``shadow`` tick, labelled with the operator's command;
- **intervention** (:data:`INTERVENTION`): an ``autonomous`` or ``baseline`` tick on which the operator
  took over (HG-DAgger's correction), labelled with the operator's command;
- **policy** (:data:`POLICY`), only with ``policy_pairs`` (Sirius-style retraining): an ``autonomous``
  tick the policy drove itself, labelled with the policy's own command. These carry, per pair, the time
  until the next takeover in the same run of autonomous ticks (``until_intervention_s``, inf if none),
  so the weighting can tell the policy ticks that led to a correction from the rest.

An operator's command must be finite and fresh (no older than ``max_human_age_s``: an older command is
what the operator did *before*, not a reaction to this observation). Every other tick is left out,
and counted under exactly one of :data:`PAIR_REASONS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from recorder.arrays import SessionArrays
from recorder.model import TICK_PERIOD_S, Mode

DEMO, INTERVENTION, POLICY = 0, 1, 2
"""Pair sources."""
SOURCE_NAMES = {"demonstration": DEMO, "intervention": INTERVENTION, "policy": POLICY}
PAIR_REASONS = ("not_human_driven", "no_human_command", "stale_human_command", "nonfinite_command")
"""Why a tick is not a pair although its observation may be fine (checked before the observation's)."""

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class PairCandidates:
    """Per tick: is it a candidate pair, its label, its source; and why each other tick is not."""

    candidate: BoolArray
    label: npt.NDArray[np.float32]
    """``(ticks, 2)``: the command to imitate (NaN where none)."""
    source: npt.NDArray[np.int8]
    """:data:`DEMO`, :data:`INTERVENTION` or :data:`POLICY` (-1: not a candidate)."""
    until_intervention_s: F64
    """Per tick, seconds until the next takeover within the same run of autonomous ticks (inf: none)."""
    counts: dict[str, int]
    """Ticks left out per :data:`PAIR_REASONS`."""


def pair_candidates(arrays: SessionArrays, max_human_age_s: float, policy_pairs: bool) -> PairCandidates:
    mode = arrays.mode
    corrected = np.isin(mode, (Mode.AUTONOMOUS, Mode.BASELINE)) & arrays.intervention
    human_driven = np.isin(mode, (Mode.MANUAL, Mode.SHADOW)) | corrected
    with np.errstate(invalid="ignore"):
        fresh = np.isfinite(arrays.human_age) & (arrays.human_age <= max_human_age_s)
    finite = np.isfinite(arrays.human).all(axis=1)
    n = len(mode)
    label = arrays.human.astype(np.float32)
    source = np.where(corrected, INTERVENTION, DEMO).astype(np.int8)
    own = np.zeros(n, dtype=bool)
    if policy_pairs:
        own = (
            (mode == Mode.AUTONOMOUS)
            & ~arrays.intervention
            & arrays.controller_valid
            & np.isfinite(arrays.controller).all(axis=1)
        )
        label = np.where(own[:, None], arrays.controller.astype(np.float32), label)
        source = np.where(own, POLICY, source).astype(np.int8)
    human_ok = human_driven & arrays.human_valid & fresh & finite
    counts: dict[str, int] = {}
    left = ~own
    for reason, bad in zip(PAIR_REASONS, (~human_driven, ~arrays.human_valid, ~fresh, ~finite), strict=True):
        hit = left & bad
        counts[reason] = int(hit.sum())
        left &= ~hit
    candidate = human_ok | own
    source = np.where(candidate, source, -1).astype(np.int8)
    return PairCandidates(candidate, label, source, _until_intervention(arrays), counts)


def _until_intervention(arrays: SessionArrays) -> F64:
    """Seconds from each tick to the next takeover start in the same autonomous run (inf if none)."""
    n = len(arrays.mode)
    out = np.full(n, math.inf)
    autonomous = arrays.mode == Mode.AUTONOMOUS
    next_start = math.inf
    for i in range(n - 1, -1, -1):
        if not autonomous[i]:
            next_start = math.inf
            continue
        if arrays.intervention[i] and (i == 0 or not arrays.intervention[i - 1] or not autonomous[i - 1]):
            next_start = float(i)
        if not arrays.intervention[i] and math.isfinite(next_start):
            out[i] = (next_start - i) * TICK_PERIOD_S
    return out


__all__ = [
    "DEMO",
    "INTERVENTION",
    "PAIR_REASONS",
    "POLICY",
    "SOURCE_NAMES",
    "PairCandidates",
    "pair_candidates",
]
