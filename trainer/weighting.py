"""Pair weights for retraining on interventions: none, IWR, and Sirius-style.

After a round of autonomous driving with takeovers, the data holds three kinds of pairs
(:mod:`trainer.pairs`): demonstrations (``N_d``), interventions (``N_i``: the operator's corrections)
and, for Sirius, the policy's own ticks (``N_p``). Interventions are few but are exactly the states
the policy gets wrong, so plain regression under-weights them. The weight ``w`` of a pair scales its
squared error.

``none``
    ``w = 1`` for every human pair (demonstrations and interventions, plain HG-DAgger aggregation).

``iwr`` (Intervention Weighted Regression, Mandlekar et al. 2020)
    Demonstrations ``w = 1``; interventions ``w = N_d / N_i``, so that the interventions weigh as much
    in total as all demonstrations together (``w = 1`` when either class is empty). Policy ticks are
    not used.

``sirius`` (after Sirius, Liu et al. 2022: learning on the job from deployment data)
    The policy's ticks are used too, labelled with its own command, and split by what followed:

    - *pre-intervention*: policy ticks less than ``pre_window_s`` (2 s) before a takeover, the ticks
      that led to the correction: ``w = pre_weight`` (0.1, down-weighted: they show what not to do);
    - other policy ticks: ``w = policy_weight`` (1: the policy's own behaviour where nobody objected);
    - demonstrations: ``w = 1``;
    - interventions: ``w = W / N_i`` with ``W`` the summed weight of all other pairs, so that
      interventions carry half the total weight (up-weighted, as IWR does, against everything else).

The weights are computed on the whole dataset before the split; the test MSE is reported with the
same weights, so compare weightings by closed-loop evaluation, not by that number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
import numpy.typing as npt

from trainer.dataset import Dataset
from trainer.pairs import DEMO, INTERVENTION, POLICY

WeightingName = Literal["none", "iwr", "sirius"]
WEIGHTINGS: tuple[WeightingName, ...] = get_args(WeightingName)
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SiriusConfig:
    pre_window_s: float = 2.0
    """Policy ticks this close before a takeover are pre-intervention."""
    pre_weight: float = 0.1
    policy_weight: float = 1.0

    def __post_init__(self) -> None:
        for name in ("pre_window_s", "pre_weight", "policy_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SiriusConfig.{name} must be a finite number >= 0, got {value!r}")


def check_weighting(name: str) -> WeightingName:
    for known in WEIGHTINGS:
        if name == known:
            return known
    raise ValueError(f"unknown weighting {name!r}; expected one of {', '.join(WEIGHTINGS)}")


def pair_weights(dataset: Dataset, weighting: WeightingName, sirius: SiriusConfig | None = None) -> F64:
    """Per-pair weights of ``dataset`` under ``weighting`` (see the module's formulas)."""
    check_weighting(weighting)
    source = dataset.source
    demo = source == DEMO
    intervention = source == INTERVENTION
    policy = source == POLICY
    w = np.zeros(len(source))
    if weighting == "none":
        w[demo | intervention] = 1.0
        return w
    n_int = int(intervention.sum())
    if weighting == "iwr":
        n_demo = int(demo.sum())
        w[demo] = 1.0
        w[intervention] = n_demo / n_int if n_int and n_demo else 1.0
        return w
    cfg = sirius or SiriusConfig()
    pre = policy & (dataset.until_intervention_s <= cfg.pre_window_s)
    w[demo] = 1.0
    w[policy & ~pre] = cfg.policy_weight
    w[pre] = cfg.pre_weight
    others = float(w.sum())
    w[intervention] = others / n_int if n_int and others > 0 else 1.0
    return w


def weighting_summary(dataset: Dataset, weights: F64) -> dict[str, dict[str, float]]:
    """Per source: pairs and their total weight (what a retrain panel shows)."""
    out: dict[str, dict[str, float]] = {}
    for name, code in (("demonstration", DEMO), ("intervention", INTERVENTION), ("policy", POLICY)):
        sel = dataset.source == code
        out[name] = {"pairs": int(sel.sum()), "weight": float(weights[sel].sum())}
    return out


__all__ = [
    "WEIGHTINGS",
    "SiriusConfig",
    "WeightingName",
    "check_weighting",
    "pair_weights",
    "weighting_summary",
]
