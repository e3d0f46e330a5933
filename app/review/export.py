"""What a reviewer takes away: the ticks as CSV, the session's figures as PNG.

The CSV has one row per tick with every recorded quantity aligned on it (the same alignment the
trainer reads), in SI units with angles in degrees, and a column saying whether a review label
excludes the tick, so a spreadsheet or pandas sees exactly what training sees. Empty cells are
quantities the tick lacks (no operator command, no ground truth). The columns are
:data:`app.review.columns.TICK_COLUMNS`, which the LeRobot export carries too.
"""

from __future__ import annotations

import csv
import io
import math
import tempfile
from pathlib import Path

import numpy as np

from app.review.columns import COLUMN_NAMES, FLAG_BITS, TICK_COLUMNS, TickColumn, Values
from app.review.session import PANELS, ReviewSession
from recorder.arrays import SessionArrays
from recorder.labels import SessionLabels

CSV_COLUMNS = COLUMN_NAMES
"""The CSV's header: :data:`app.review.columns.TICK_COLUMNS`' names (the LeRobot export's too)."""


def _flag_text(value: int) -> str:
    return "|".join(name for bit, name in FLAG_BITS.items() if value & bit)


def _cells(column: TickColumn, values: Values) -> list[str]:
    """One column as CSV cells: floats with the column's decimals (empty where absent), codes by name."""
    if column.codes is not None:
        return [column.codes.get(v, str(v)) for v in values.tolist()]
    if column.bits is not None:
        cache: dict[int, str] = {}
        return [cache.setdefault(v, _flag_text(v)) for v in values.tolist()]
    if column.digits is None:
        return [str(int(v)) for v in values.tolist()]
    digits = column.digits
    return ["" if not math.isfinite(v) else f"{v:.{digits}f}" for v in values.astype(np.float64).tolist()]


def ticks_csv(arrays: SessionArrays, labels: SessionLabels) -> bytes:
    """Every tick as a CSV row (see :data:`CSV_COLUMNS`), UTF-8 with a header line."""
    columns = [_cells(column, column.values(arrays, labels)) for column in TICK_COLUMNS]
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
