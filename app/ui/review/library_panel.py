"""The library panel: every session of the folder in a table, pick one and open it; recover a
truncated file in place (the salvaged copy is written beside it, the original is never touched)."""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import viser

from app.core.recording import free_path
from app.review.library import LibraryEntry, duration_text, modes_text, notable, scan_library
from recorder.labels import labels_path

log = logging.getLogger(__name__)

_NONE = "–"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def library_markdown(entries: Sequence[LibraryEntry]) -> str:
    """The library as a Markdown table: sessions first, then the files that cannot be opened."""
    if not entries:
        return "*No `.mcap` files here.*"
    lines = ["| # | session | start (UTC) | length | modes | notable |", "|---|---|---|---|---|---|"]
    for k, e in enumerate(entries, start=1):
        if not e.ok:
            lines.append(f"| {k} | ⚠ {_cell(Path(e.path).name)} | **{e.status}** | | | |")
            continue
        start = (e.start or "")[5:16].replace("T", " ")  # MM-DD hh:mm; the year is in the details
        length = duration_text(e.duration_s)
        lines.append(f"| {k} | {_cell(e.name)} | {start} | {length} | {modes_text(e)} | {notable(e)} |")
    return "\n".join(lines)


def entry_details(entry: LibraryEntry) -> str:
    if not entry.ok:
        hint = " Recover writes the complete part to a new file beside it." if entry.recoverable else ""
        return f"**{entry.status}**: {_cell(entry.reason)}.{hint}"
    start = (entry.start or "")[:19].replace("T", " ")
    parts = [
        f"**{_cell(entry.name)}** · {start} UTC · {entry.ticks:,} ticks · {entry.file_size / 1e6:.1f} MB"
    ]
    if entry.intervention_ticks:
        parts.append(f"{entry.intervention_ticks:,} intervention ticks")
    if entry.policy:
        parts.append(f"policy `{_cell(entry.policy)}`")
    if entry.source:
        parts.append(f"from {_cell(entry.source)}")
    text = " · ".join(parts)
    if entry.notes:
        text += f"\n\nNotes: {_cell(entry.notes)}"
    return text


class LibraryPanel:
    """Lists ``sources``; ``on_open(path)`` opens a session (and raises nothing: it reports)."""

    def __init__(
        self,
        server: viser.ViserServer,
        sources: Sequence[Path | str],
        on_open: Callable[[str], str | None],
        selection: Any = None,
    ) -> None:
        self.sources = list(sources)
        self.selection = selection
        """Which sessions of an ``s3://`` source to list (``app.fleet.index.IndexFilter``)."""
        self.on_open = on_open
        self.entries: list[LibraryEntry] = []
        self._by_option: dict[str, LibraryEntry] = {}
        self._lock = threading.Lock()
        self.on_rescan: Callable[[], None] | None = None
        """Called after every rescan (the compare list follows the library)."""
        gui = server.gui
        with gui.add_folder("Library"):
            self.table = gui.add_markdown("")
            self.choice = gui.add_dropdown("Session", (_NONE,))
            self.details = gui.add_markdown("")
            self.open_button = gui.add_button("Open", icon=viser.Icon.PLAYER_PLAY)
            self.recover_button = gui.add_button("Recover", icon=viser.Icon.TOOL, visible=False)
            self.rescan_button = gui.add_button("Rescan folder", icon=viser.Icon.REFRESH)
            self.message = gui.add_markdown("")
        self.choice.on_update(lambda _: self._show_details())
        self.open_button.on_click(lambda _: self._open())
        self.recover_button.on_click(lambda _: self._recover())
        self.rescan_button.on_click(lambda _: self.rescan())
        self.rescan()

    @staticmethod
    def option(index: int, entry: LibraryEntry) -> str:
        if not entry.ok:
            return f"{index}. ⚠ {Path(entry.path).name} ({entry.status})"
        start = (entry.start or "")[:16].replace("T", " ")
        return f"{index}. {entry.name} · {start} · {duration_text(entry.duration_s)}"

    def rescan(self, select: str | None = None) -> None:
        previous = self.selected.path if self.selected is not None else None
        self.entries = scan_library(self.sources, self.selection)
        self._by_option = {self.option(k, e): e for k, e in enumerate(self.entries, start=1)}
        self.table.content = library_markdown(self.entries)
        options = tuple(self._by_option) or (_NONE,)
        self.choice.options = options
        wanted = select or previous
        match = next((o for o, e in self._by_option.items() if e.path == wanted), None)
        self.choice.value = match or options[0]  # type: ignore[misc]
        self._show_details()
        if self.on_rescan is not None:
            self.on_rescan()

    @property
    def selected(self) -> LibraryEntry | None:
        return self._by_option.get(self.choice.value) if hasattr(self, "choice") else None

    def select(self, path: str) -> None:
        """Show ``path`` as the chosen session (it was opened some other way)."""
        wanted = os.path.realpath(path)
        match = next((o for o, e in self._by_option.items() if os.path.realpath(e.path) == wanted), None)
        if match is not None and self.choice.value != match:
            self.choice.value = match  # type: ignore[misc]

    def _show_details(self) -> None:
        entry = self.selected
        self.details.content = entry_details(entry) if entry is not None else ""
        self.open_button.disabled = entry is None or not entry.ok
        self.recover_button.visible = entry is not None and entry.recoverable

    def _open(self) -> None:
        entry = self.selected
        if entry is None or not entry.ok:
            return
        self.message.content = f"Opening {Path(entry.path).name}…"
        problem = self.on_open(entry.path)
        self.message.content = f"**Could not open:** {problem}" if problem else ""

    def _recover(self) -> None:
        with self._lock:  # two clicks must not both write the same free name
            self._recover_selected()

    def _recover_selected(self) -> None:
        from recorder.recover import recover

        entry = self.selected
        if entry is None or not entry.recoverable:
            return
        source = Path(entry.path)
        target = free_path(source.parent, f"{source.stem}-recovered", ".mcap")
        try:
            report = recover(source, target)
        except (OSError, ValueError) as exc:
            self.message.content = f"**Recover failed:** {exc}"
            return
        if report.ticks == 0:
            target.unlink(missing_ok=True)
            labels_path(target).unlink(missing_ok=True)
            self.message.content = (
                "**Nothing to recover:** no complete chunk of ticks is in the file "
                "(it was cut before the recorder wrote its first chunk)."
            )
            return
        self.message.content = (
            f"Recovered {report.ticks:,} ticks into `{target.name}` (the original is kept as it was)."
        )
        self.rescan(select=str(target))


__all__ = ["LibraryPanel", "entry_details", "library_markdown"]
