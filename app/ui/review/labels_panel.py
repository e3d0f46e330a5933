"""Labels: mark a stretch (start and end at the playhead), exclude it from training or tag it.

Labels are saved at once beside the session (``recorder.labels``; the recording itself is never
rewritten). After every change the panel says how many candidate pairs training now leaves out,
computed by the trainer's own dataset code with its default settings, so what is shown is what the
next training (``followme train`` or the live Retrain panel) does.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import viser

from app.review.library import duration_text
from app.review.session import ReviewSession
from recorder.labels import LABEL_KINDS, LabelsError, Segment, SessionLabels, load_labels, save_labels
from trainer.dataset import LABEL_REASON, DatasetConfig, session_data
from trainer.errors import DatasetError

_NONE = "–"


def training_impact(review: ReviewSession) -> str:
    """What the trainer (default settings) leaves out of this session because of its labels."""
    covered = int(review.labels.excluded_mask(review.arrays.stamp_ns).sum())
    if not review.labels.excluded:
        return "No excluded segments: training uses every usable pair."
    try:
        report = session_data(review.arrays, DatasetConfig()).report
    except DatasetError as exc:
        return f"{covered:,} ticks excluded. (This session gives no training pairs anyway: {exc.cause}.)"
    left_out = report.dropped.get(LABEL_REASON, 0)
    return (
        f"{covered:,} ticks lie in excluded segments: training leaves out **{left_out:,} pairs** "
        f"and keeps {report.pairs:,}."
    )


class LabelsPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        playhead_s: Callable[[], float],
        seek_row: Callable[[int], None],
        on_change: Callable[[ReviewSession], None],
    ) -> None:
        self.playhead_s = playhead_s
        self.seek_row = seek_row
        self.on_change = on_change
        self.review: ReviewSession | None = None
        self.start_s: float | None = None
        self.end_s: float | None = None
        gui = server.gui
        with gui.add_folder("Labels", expand_by_default=False):
            self.marks = gui.add_markdown("")
            self.mark_start = gui.add_button("Mark start here", disabled=True)
            self.mark_end = gui.add_button("Mark end here", disabled=True)
            self.kind = gui.add_dropdown("Kind", LABEL_KINDS, initial_value="exclude")
            self.tag = gui.add_text("Tag", initial_value="")
            self.add = gui.add_button("Add label", icon=viser.Icon.TAG, disabled=True)
            self.existing = gui.add_dropdown("Saved labels", (_NONE,))
            self.go = gui.add_button("Go to label", disabled=True)
            self.delete = gui.add_button("Delete label", icon=viser.Icon.TRASH, color="red", disabled=True)
            self.impact = gui.add_markdown("")
            self.message = gui.add_markdown("")
        self.mark_start.on_click(lambda _: self._mark(start=True))
        self.mark_end.on_click(lambda _: self._mark(start=False))
        self.add.on_click(lambda _: self._add())
        self.go.on_click(lambda _: self._go())
        self.delete.on_click(lambda _: self._delete())
        self._options: dict[str, Segment] = {}
        self._lock = threading.RLock()
        """viser runs callbacks on a thread pool: two clicks (or two browsers) edit one at a time."""
        self._show_marks()

    def load(self, review: ReviewSession) -> None:
        with self._lock:
            self.review = review
            self.start_s = self.end_s = None
            for button in (self.mark_start, self.mark_end):
                button.disabled = False
            self.message.content = (
                f"**The labels file cannot be read:** {review.labels_problem}. Fix or delete it; until then "
                "no label is shown, none can be added here, and training refuses this session."
                if review.labels_problem
                else ""
            )
            self._refresh()

    def _mark(self, *, start: bool) -> None:
        if start:
            self.start_s = self.playhead_s()
        else:
            self.end_s = self.playhead_s()
        self._show_marks()

    def _show_marks(self) -> None:
        start = duration_text(self.start_s) if self.start_s is not None else "–"
        end = duration_text(self.end_s) if self.end_s is not None else "–"
        self.marks.content = f"Segment: start **{start}**, end **{end}** (move the playhead, then mark)"
        review = self.review
        writable = review is not None and not review.labels_problem
        self.add.disabled = not writable or self.start_s is None or self.end_s is None

    def _add(self) -> None:
        with self._lock:
            review = self.review
            if review is None or self.start_s is None or self.end_s is None:
                return
            first, last = sorted((self.start_s, self.end_s))
            kind = self.kind.value
            segment = Segment(
                kind=kind,
                start_ns=review.stamp_at(first),
                end_ns=review.stamp_at(last),
                tag=self.tag.value.strip(),
            )
            if self._change(review, lambda labels: labels.add(segment), select=segment.id):
                what = "Excluded" if kind == "exclude" else "Tagged"
                self.message.content = f"{what} {duration_text(first)}–{duration_text(last)}."
                self.start_s = self.end_s = None
                self._show_marks()

    def _selected(self) -> Segment | None:
        return self._options.get(self.existing.value)

    def _go(self) -> None:
        segment = self._selected()
        if segment is not None and self.review is not None:
            self.seek_row(self.review.row_at(self.review.label_time(segment.start_ns)))

    def _delete(self) -> None:
        with self._lock:
            segment = self._selected()
            review = self.review
            if segment is None or review is None:
                return
            if self._change(review, lambda labels: labels.remove(segment.id)):
                self.message.content = f"Deleted the label {self.existing.value.split('. ', 1)[-1]}."

    def _change(
        self, review: ReviewSession, edit: Callable[[SessionLabels], SessionLabels], select: str | None = None
    ) -> bool:
        """Apply ``edit`` to the labels as they are on disk now (another browser or process may have
        changed them since this session was opened) and save; False (and a message) if it failed."""
        if review.labels_problem:
            return False
        try:
            labels = edit(load_labels(review.path))
            save_labels(review.path, labels)
        except LabelsError as exc:
            self.message.content = f"**Labels not saved:** {exc}"
            return False
        except KeyError:  # show what is on disk now
            review.labels = load_labels(review.path)
            self._refresh()
            self.on_change(review)
            self.message.content = "That label was already deleted (by another browser?)."
            return False
        except OSError as exc:
            self.message.content = f"**Labels not saved:** {exc.strerror or exc}"
            return False
        review.labels = labels
        self._refresh(select)
        self.on_change(review)
        return True

    def _refresh(self, select: str | None = None) -> None:
        review = self.review
        if review is None:
            return
        self._options = {}
        for segment in sorted(review.labels.segments, key=lambda s: s.start_ns):
            span = (
                f"{duration_text(review.label_time(segment.start_ns))}–"
                f"{duration_text(review.label_time(segment.end_ns))}"
            )
            text = f"{segment.kind} {span}" + (f" · {segment.tag}" if segment.tag else "")
            self._options[f"{len(self._options) + 1}. {text}"] = segment
        options = tuple(self._options) or (_NONE,)
        self.existing.options = options
        chosen = next((o for o, s in self._options.items() if s.id == select), options[0])
        self.existing.value = chosen  # type: ignore[misc]
        for button in (self.go, self.delete):
            button.disabled = not self._options or bool(review.labels_problem)
        self.impact.content = training_impact(review)
        self._show_marks()


__all__ = ["LabelsPanel", "training_impact"]
