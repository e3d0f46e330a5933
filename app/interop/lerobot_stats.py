"""Feature statistics the way LeRobot keeps them: per episode, then aggregated over the dataset.

LeRobot (0.4.4, ``lerobot.datasets.compute_stats``) stores for every feature ``min``, ``max``, ``mean``,
``std``, ``count`` and the quantiles ``q01 q10 q50 q90 q99``, one value per element of the feature (a
vector's stats are vectors, a scalar's are 1-vectors, ``count`` is ``[frames]``). Each episode's are
kept in its row of the episodes table (``stats/<feature>/<stat>``); ``meta/stats.json`` is their
aggregate: min of the mins, max of the maxes, the count-weighted mean, the pooled variance
(``Σ n·(σ² + (μ - μ_total)²) / Σ n``) and count-weighted quantiles, exactly as LeRobot's
``aggregate_stats`` combines episodes, so a dataset followme appends to has the stats LeRobot would
compute from the same episodes.

Two differences, both on purpose: the per-episode quantiles are exact (``numpy.quantile``; LeRobot
estimates them from a 5000-bin histogram, which differs in the 4th digit), and NaN cells (a quantity
the tick lacks, the CSV's empty cells) are left out of a scalar feature's stats, with ``count`` the
number of real values; a feature without any real value in an episode has no stats there
(``count`` 0, the rest null) and one without any in the dataset is absent from ``stats.json``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
STAT_NAMES = ("min", "max", "mean", "std", "count", *QUANTILES)

Stats = dict[str, npt.NDArray[np.float64]]
"""One feature's statistics: stat name -> a 1-D array (one value per element; ``count`` holds one)."""


def feature_stats(values: npt.NDArray[Any]) -> Stats | None:
    """One episode's stats of one feature (``values``: frames, or frames x elements); ``None`` if empty.

    Rows with a NaN are left out (only scalar features hold NaN: the per-tick columns)."""
    data = values.astype(np.float64).reshape(len(values), -1)
    data = data[np.isfinite(data).all(axis=1)]
    if len(data) == 0:
        return None
    stats: Stats = {
        "min": data.min(axis=0),
        "max": data.max(axis=0),
        "mean": data.mean(axis=0),
        "std": data.std(axis=0),
        "count": np.array([len(data)], dtype=np.float64),
    }
    for name, q in QUANTILES.items():
        stats[name] = np.quantile(data, q, axis=0)
    return stats


def aggregate(per_episode: Iterable[Stats | None]) -> Stats | None:
    """Several episodes' stats of one feature as one (LeRobot's ``aggregate_feature_stats``)."""
    episodes = [s for s in per_episode if s is not None and s["count"][0] > 0]
    if not episodes:
        return None
    counts = np.array([s["count"][0] for s in episodes])[:, None]
    total = counts.sum()
    means = np.stack([s["mean"] for s in episodes])
    mean = (means * counts).sum(axis=0) / total
    spread = np.stack([s["std"] for s in episodes]) ** 2 + (means - mean) ** 2
    variance = (spread * counts).sum(axis=0) / total
    out: Stats = {
        "min": np.stack([s["min"] for s in episodes]).min(axis=0),
        "max": np.stack([s["max"] for s in episodes]).max(axis=0),
        "mean": mean,
        "std": np.sqrt(variance),
        "count": np.array([total]),
    }
    for name in QUANTILES:
        out[name] = (np.stack([s[name] for s in episodes]) * counts).sum(axis=0) / total
    return out


def stats_columns(features: Iterable[str], per_episode: Mapping[str, Stats | None]) -> dict[str, Any]:
    """One episode's stats as the episodes table's flat columns ``stats/<feature>/<stat>`` (lists)."""
    row: dict[str, Any] = {}
    for feature in features:
        stats = per_episode.get(feature)
        for name in STAT_NAMES:
            if stats is None:
                row[f"stats/{feature}/{name}"] = [0] if name == "count" else None
            elif name == "count":
                row[f"stats/{feature}/{name}"] = [int(stats[name][0])]
            else:
                row[f"stats/{feature}/{name}"] = stats[name].tolist()
    return row


def stats_from_columns(row: Mapping[str, Any], features: Iterable[str]) -> dict[str, Stats | None]:
    """The inverse of :func:`stats_columns`: a stored episode row's stats back as arrays."""
    out: dict[str, Stats | None] = {}
    for feature in features:
        count = row.get(f"stats/{feature}/count")
        if not count or count[0] == 0:
            out[feature] = None
            continue
        out[feature] = {n: np.asarray(row[f"stats/{feature}/{n}"], dtype=np.float64) for n in STAT_NAMES}
    return out


def stats_json(aggregated: Mapping[str, Stats | None]) -> dict[str, dict[str, list[float]]]:
    """``meta/stats.json``'s content: features with stats, each stat as a list (``count`` an integer)."""
    return {
        feature: {
            name: [int(v) for v in values] if name == "count" else [float(v) for v in values]
            for name, values in stats.items()
        }
        for feature, stats in aggregated.items()
        if stats is not None
    }


__all__ = ["QUANTILES", "STAT_NAMES", "Stats", "aggregate", "feature_stats", "stats_columns", "stats_json"]
