"""What a reviewer takes away: the ticks as CSV, the session's figures as PNG.

The CSV has one row per tick with every recorded quantity aligned on it (the same alignment the
trainer reads), in SI units with angles in degrees, and a column saying whether a review label
excludes the tick, so a spreadsheet or pandas sees exactly what training sees. Empty cells are
quantities the tick lacks (no operator command, no ground truth).
"""

from __future__ import annotations

import csv
import io
import math
import tempfile
from pathlib import Path

import numpy as np

from app.review.session import PANELS, ReviewSession
from recorder.arrays import SessionArrays
from recorder.labels import SessionLabels
from recorder.model import Mode, TickFlag

CSV_COLUMNS = (
    "t_s", "stamp_ns", "index", "mode", "flags", "intervention", "excluded",
    "r1_m", "a1_deg", "r1_valid", "a1_valid", "age1_s",
    "r2_m", "a2_deg", "r2_valid", "a2_valid", "age2_s",
    "human_v", "human_omega", "human_age_s", "policy_v", "policy_omega", "applied_v", "applied_omega",
    "leader_x", "leader_y", "chair_x", "chair_y", "chair_yaw_deg", "lateness_ms",
)  # fmt: skip


def _flag_text(value: int) -> str:
    return "|".join(f.name for f in TickFlag if f.value and value & f.value and f.name)


def _cells(values: np.ndarray, digits: int) -> list[str]:
    return ["" if not math.isfinite(v) else f"{v:.{digits}f}" for v in values.tolist()]


def ticks_csv(arrays: SessionArrays, labels: SessionLabels) -> bytes:
    """Every tick as a CSV row (see :data:`CSV_COLUMNS`), UTF-8 with a header line."""
    modes = {m.value: m.name.lower() for m in Mode}
    flag_cache: dict[int, str] = {}
    flags = [flag_cache.setdefault(f, _flag_text(f)) for f in arrays.flags.tolist()]
    excluded = labels.excluded_mask(arrays.stamp_ns)
    truth = arrays.truth_valid[:, None]
    leader = np.where(truth, arrays.leader_pose, np.nan)
    chair = np.where(truth, arrays.chair_pose, np.nan)
    human = np.where(arrays.human_valid[:, None], arrays.human, np.nan)
    policy = np.where(arrays.controller_valid[:, None], arrays.controller, np.nan)
    columns = [
        _cells(arrays.t, 3),
        [str(v) for v in arrays.stamp_ns.tolist()],
        [str(v) for v in arrays.index.tolist()],
        [modes.get(v, str(v)) for v in arrays.mode.tolist()],
        flags,
        [str(int(v)) for v in arrays.intervention.tolist()],
        [str(int(v)) for v in excluded.tolist()],
    ]
    for radio in (0, 1):
        columns += [
            _cells(arrays.ranges[:, radio], 4),
            _cells(np.degrees(arrays.aoas[:, radio]), 3),
            [str(int(v)) for v in arrays.range_valid[:, radio].tolist()],
            [str(int(v)) for v in arrays.aoa_valid[:, radio].tolist()],
            _cells(arrays.uwb_age[:, radio], 4),
        ]
    columns += [
        _cells(human[:, 0], 4),
        _cells(human[:, 1], 4),
        _cells(arrays.human_age, 4),
        _cells(policy[:, 0], 4),
        _cells(policy[:, 1], 4),
        _cells(arrays.applied[:, 0], 4),
        _cells(arrays.applied[:, 1], 4),
        _cells(leader[:, 0], 4),
        _cells(leader[:, 1], 4),
        _cells(chair[:, 0], 4),
        _cells(chair[:, 1], 4),
        _cells(np.degrees(chair[:, 2]), 3),
        _cells(arrays.lateness * 1e3, 3),
    ]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    writer.writerows(zip(*columns, strict=True))
    return out.getvalue().encode("utf-8")


def timeline_figure(review: ReviewSession, path: Path) -> Path:
    """The plots of the review page over the whole session, one panel each, with the mode bands."""
    from app.evaluation.figures import plt, save_figure

    fig, axes = plt.subplots(len(PANELS), 1, figsize=(11, 2.1 * len(PANELS)), sharex=True)
    colours = {"manual": "#e8eef8", "shadow": "#efe8f8", "autonomous": "#e6f4ea", "baseline": "#f6efe0"}
    t = review.arrays.t
    for axis, panel in zip(axes, PANELS, strict=True):
        for band in review.mode_bands():
            axis.axvspan(band.t0, band.t1, color=colours.get(band.kind, "#f0f0f0"), lw=0)
        for band in review.intervention_bands():
            axis.axvspan(band.t0, band.t1, color="#fde2c8", lw=0)
        for segment in review.labels.excluded:
            axis.axvspan(
                review.label_time(segment.start_ns),
                review.label_time(segment.end_ns),
                color="#c82828",
                alpha=0.18,
                lw=0,
            )
        for spec in panel.series:
            axis.plot(t, review.channels[spec.key], color=spec.color, lw=0.8, label=spec.label)
        axis.set_ylabel(panel.unit or "")
        axis.set_title(panel.title, fontsize=9, loc="left")
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper right", fontsize=7, ncol=len(panel.series))
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"{review.name}: {review.duration_s:.0f} s, {len(review)} ticks")
    fig.tight_layout()
    return save_figure(fig, path)


def figures_png(review: ReviewSession) -> dict[str, bytes]:
    """The session's figures by file name: the timeline and the run figure of ``followme evaluate``."""
    from app.evaluation.figures import run_figure

    stem = Path(review.path).stem
    out: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory() as folder:
        timeline = timeline_figure(review, Path(folder) / f"{stem}-timeline.png")
        run = run_figure(review.series, Path(folder) / f"{stem}-run.png", title=review.name)
        for figure in (timeline, run):
            out[figure.name] = figure.read_bytes()
    return out


__all__ = ["CSV_COLUMNS", "figures_png", "ticks_csv", "timeline_figure"]
