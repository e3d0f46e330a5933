"""Downloads (the session file, its ticks as CSV, its figures as PNG) and the comparison of the open
session's metrics with another session's."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import viser

from app.evaluation.metrics import run_metrics
from app.review.compare import compare_markdown
from app.review.export import figures_png, ticks_csv
from app.review.library import LibraryEntry
from app.review.session import ReviewSession
from recorder.errors import SessionError
from recorder.reader import read_session

_NONE = "–"


class ExchangePanel:
    def __init__(self, server: viser.ViserServer, entries: Callable[[], Sequence[LibraryEntry]]) -> None:
        self.entries = entries
        self.review: ReviewSession | None = None
        gui = server.gui
        with gui.add_folder("Downloads", expand_by_default=False):
            self.session_file = gui.add_button(
                "Session file (.mcap)", icon=viser.Icon.DOWNLOAD, disabled=True
            )
            self.csv = gui.add_button("Ticks (.csv)", icon=viser.Icon.DOWNLOAD, disabled=True)
            self.figures = gui.add_button("Figures (.png)", icon=viser.Icon.DOWNLOAD, disabled=True)
            self.download_message = gui.add_markdown("")
        with gui.add_folder("Compare", expand_by_default=False):
            self.other = gui.add_dropdown("With", (_NONE,))
            self.compare = gui.add_button("Compare", icon=viser.Icon.ARROWS_DIFF, disabled=True)
            self.table = gui.add_markdown("")
        self.session_file.on_click(lambda event: self._send(event, "mcap"))
        self.csv.on_click(lambda event: self._send(event, "csv"))
        self.figures.on_click(lambda event: self._send(event, "png"))
        self.compare.on_click(lambda _: self._compare())
        self._others: dict[str, str] = {}

    def load(self, review: ReviewSession) -> None:
        self.review = review
        for button in (self.session_file, self.csv, self.figures, self.compare):
            button.disabled = False
        self.table.content = ""
        self.refresh_others()

    def refresh_others(self) -> None:
        current = self.review.path if self.review is not None else None
        self._others = {
            f"{k}. {e.name}": e.path
            for k, e in enumerate(self.entries(), start=1)
            if e.ok and e.path != current
        }
        options = tuple(self._others) or (_NONE,)
        self.other.options = options

    def _send(self, event: Any, kind: str) -> None:
        review, client = self.review, event.client
        if review is None or client is None:
            return
        stem = Path(review.path).stem
        self.download_message.content = "Preparing…"
        try:
            if kind == "mcap":
                files = {Path(review.path).name: Path(review.path).read_bytes()}
            elif kind == "csv":
                files = {f"{stem}.csv": ticks_csv(review.arrays, review.labels)}
            else:
                files = figures_png(review)
        except (OSError, ValueError, RuntimeError) as exc:  # the file went away, a figure failed
            self.download_message.content = f"**Not sent:** {exc}"
            return
        for name, content in files.items():
            client.send_file_download(name, content, save_immediately=True)
        self.download_message.content = "Sent " + ", ".join(f"`{n}`" for n in files) + "."

    def _compare(self) -> None:
        review = self.review
        path = self._others.get(self.other.value)
        if review is None or path is None:
            return
        try:
            other = read_session(path)
        except (SessionError, OSError) as exc:
            self.table.content = f"**Cannot read it:** {exc}"
            return
        name = other.metadata.get("session_name") or Path(path).stem
        self.table.content = compare_markdown(review.metrics, run_metrics(other), review.name, name)


__all__ = ["ExchangePanel"]
