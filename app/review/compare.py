"""Two sessions' closed-loop metrics side by side (e.g. the baseline and a policy on one scenario).

The figures are :class:`app.evaluation.metrics.RunMetrics`, the same ones ``followme evaluate`` and
``table2`` report. Each row says which side is better where "better" is clear (lower angle error,
lower jerk, fewer stops); rows without a direction (mean speed, mean distance) say nothing.
A comparison of two sessions whose geometry came from different sources (ground truth against UWB)
is flagged, because their distances and angles are not measured alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from app.evaluation.metrics import RunMetrics

Better = Literal["lower", "higher", ""]

ROWS: tuple[tuple[str, str, str, Better], ...] = (
    ("angle_mae_deg", "angle MAE", "°", "lower"),
    ("angle_max_deg", "angle max", "°", "lower"),
    ("distance_mean_m", "distance mean", "m", ""),
    ("min_distance_m", "closest approach", "m", ""),
    ("max_distance_m", "farthest", "m", "lower"),
    ("speed_mean", "speed mean", "m/s", ""),
    ("speed_std", "speed spread", "m/s", ""),
    ("accel_rms", "accel RMS", "m/s²", "lower"),
    ("jerk_rms", "jerk RMS", "m/s³", "lower"),
    ("yaw_jerk_rms", "yaw jerk RMS", "rad/s³", "lower"),
    ("out_of_view_s", "leader out of view", "s", "lower"),
    ("safety_stop_ticks", "safety-stop ticks", "", "lower"),
    ("interventions", "interventions", "", "lower"),
    ("duration_s", "duration", "s", ""),
)


@dataclass(frozen=True)
class CompareRow:
    key: str
    label: str
    unit: str
    a: float
    b: float
    better: str
    """``a``, ``b``, ``same`` or ``""`` (no direction, or a value missing)."""

    @property
    def delta(self) -> float:
        return self.b - self.a


def compare_metrics(a: RunMetrics, b: RunMetrics) -> list[CompareRow]:
    rows = []
    for key, label, unit, direction in ROWS:
        va, vb = float(getattr(a, key)), float(getattr(b, key))
        better = ""
        if direction and math.isfinite(va) and math.isfinite(vb):
            if math.isclose(va, vb, rel_tol=1e-9, abs_tol=1e-12):
                better = "same"
            else:
                lower_wins = direction == "lower"
                better = "a" if (va < vb) == lower_wins else "b"
        rows.append(CompareRow(key, label, unit, va, vb, better))
    return rows


def _cell(value: float) -> str:
    if not math.isfinite(value):
        return "–"
    return f"{value:.0f}" if float(value).is_integer() and abs(value) >= 10 else f"{value:.3g}"


def compare_markdown(a: RunMetrics, b: RunMetrics, name_a: str, name_b: str) -> str:
    """A Markdown table: one row per figure, the better side in bold."""
    lines = [f"| | {name_a} | {name_b} |", "|---|---|---|"]
    for row in compare_metrics(a, b):
        ca, cb = _cell(row.a), _cell(row.b)
        if row.better == "a":
            ca = f"**{ca}**"
        elif row.better == "b":
            cb = f"**{cb}**"
        unit = f" ({row.unit})" if row.unit else ""
        lines.append(f"| {row.label}{unit} | {ca} | {cb} |")
    if a.geometry_source != b.geometry_source:
        lines.append("")
        lines.append(
            f"*Not measured alike:* {name_a} from {a.geometry_source}, {name_b} from {b.geometry_source}."
        )
    return "\n".join(lines)


__all__ = ["ROWS", "CompareRow", "compare_markdown", "compare_metrics"]
