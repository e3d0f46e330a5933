"""The session library: what ``followme review`` lists, from summaries and metadata only.

Opening a folder of sessions must be fast and must never fail on one bad file. Each ``.mcap`` is read
through :func:`recorder.reader.read_summary` (the summary section and the metadata records: no
message is decoded), which gives the name, date, duration, the operator's notes and the policy used,
and the ``followme.stats`` record the writer adds at close gives the tick share per mode, the
intervention ticks and the event counts (e-stops, takeovers). A file that cannot be listed is kept in
the list with its status and the reason, so the operator sees it and can recover it
(``followme recover``): ``truncated`` (the recorder did not close it: a crash or a power cut),
``corrupt``, ``not-mcap`` or ``not-a-session``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from recorder.errors import (
    CorruptSessionError,
    NotASessionError,
    NotMcapError,
    SessionError,
    TruncatedSessionError,
)
from recorder.labels import LabelsError, load_labels
from recorder.reader import SessionSummary, read_summary
from recorder.writer import being_recorded

BEING_WRITTEN_S = 10.0
"""A file without its end that changed this recently is a recording in progress, not a crash (the
writer flushes at least every second): it is listed as ``recording`` and not offered for recovery."""

STATUS_BY_ERROR: tuple[tuple[type[SessionError], str], ...] = (
    (TruncatedSessionError, "truncated"),
    (CorruptSessionError, "corrupt"),
    (NotMcapError, "not-mcap"),
    (NotASessionError, "not-a-session"),
)


@dataclass(frozen=True)
class LibraryEntry:
    """One file of the library: a session's headline figures, or why it cannot be listed."""

    path: str
    status: str
    """``ok``, or why not: ``recording`` (being written now), ``truncated``, ``corrupt``, ``not-mcap``,
    ``not-a-session``, ``unreadable``."""
    reason: str = ""
    file_size: int = 0
    name: str = ""
    chair_id: str = ""
    """Which chair recorded it (``chair_id`` metadata; empty for sessions older than it)."""
    start: str | None = None
    """ISO 8601 (UTC) of the first tick."""
    duration_s: float = 0.0
    ticks: int = 0
    modes: dict[str, float] = field(default_factory=dict)
    """Share of ticks per mode (from ``followme.stats``; empty for files written without it)."""
    intervention_ticks: int | None = None
    events: dict[str, int] = field(default_factory=dict)
    """Event counts by kind (``estop``, ``takeover``, ...), when the writer recorded them."""
    policy: str = ""
    notes: str = ""
    source: str = ""
    """What made it (the ``source`` metadata: ``simulator``, ``radios``, an importer...)."""
    labels: dict[str, int] = field(default_factory=dict)
    """Review labels beside the file, counted by kind (``exclude``, ``tag``)."""
    labels_problem: str = ""
    """Why the labels file beside it cannot be read (training refuses the session until it is fixed)."""

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def recoverable(self) -> bool:
        """A truncated session's ticks can be salvaged with ``followme recover``."""
        return self.status == "truncated"

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def list_entry(path: str | os.PathLike[str]) -> LibraryEntry:
    """One file's entry; never raises for a bad file (its status and reason say what is wrong)."""
    name = os.fspath(path)
    try:
        summary = read_summary(name)
    except SessionError as exc:
        status = next((s for kind, s in STATUS_BY_ERROR if isinstance(exc, kind)), "unreadable")
        age = _age_s(name)
        if status == "truncated" and (being_recorded(name) or age < BEING_WRITTEN_S):
            reason = (
                f"{name}: written to {age:.0f} s ago: it is being recorded (or its recorder stopped just "
                "now); rescan in a moment"
            )
            return LibraryEntry(name, "recording", reason, file_size=_size(name))
        return LibraryEntry(name, status, str(exc), file_size=_size(name))
    except OSError as exc:
        return LibraryEntry(name, "unreadable", f"{name}: {exc.strerror or exc}", file_size=_size(name))
    try:
        segments = load_labels(name).segments
    except LabelsError as exc:
        return replace(_entry(summary), labels_problem=exc.cause)
    counts: dict[str, int] = {}
    for segment in segments:
        counts[segment.kind] = counts.get(segment.kind, 0) + 1
    return replace(_entry(summary), labels=counts)


def scan_library(sources: Iterable[str | os.PathLike[str]], selection: Any = None) -> list[LibraryEntry]:
    """Every ``.mcap`` in the given folders (not their subfolders) and files, oldest first.

    An ``s3://BUCKET/PREFIX`` source lists the sessions of that fleet's index, from the index alone
    (nothing is downloaded until a session is opened: :func:`app.fleet.remote.library_entries`),
    narrowed by ``selection`` (an :class:`app.fleet.index.IndexFilter`: ``--chair`` and the like).
    Sessions sort by their first tick; files that cannot be listed come last, by name.
    """
    paths: list[Path] = []
    remote: list[LibraryEntry] = []
    for source in sources:
        if isinstance(source, str) and source.startswith("s3://"):
            from app.fleet.remote import library_entries

            remote += library_entries(source, selection=selection)
            continue
        path = Path(source)
        if path.is_dir():
            paths.extend(sorted(p for p in path.glob("*.mcap") if p.is_file()))
        else:
            paths.append(path)
    entries = [list_entry(p) for p in dict.fromkeys(paths)] + remote
    return sorted(entries, key=lambda e: (not e.ok, e.start or "", e.path))


def _entry(summary: SessionSummary) -> LibraryEntry:
    meta = summary.metadata
    stats = summary.stats
    ticks = summary.tick_count
    mode_ticks = _json_dict(stats.get("mode_ticks"))
    total = sum(mode_ticks.values())
    interventions = stats.get("interventions")
    return LibraryEntry(
        path=summary.path,
        status="ok",
        file_size=summary.file_size,
        name=meta.get("session_name", "") or Path(summary.path).stem,
        chair_id=meta.get("chair_id", ""),
        start=summary.start_iso if ticks else None,
        duration_s=summary.duration_s,
        ticks=ticks,
        modes={mode: n / total for mode, n in mode_ticks.items() if n} if total else {},
        intervention_ticks=int(interventions) if interventions and interventions.isdigit() else None,
        events=_json_dict(stats.get("event_counts")),
        policy=meta.get("policy", ""),
        notes=meta.get("operator_notes", ""),
        source=meta.get("source", ""),
    )


_SHORT = {"manual": "man", "shadow": "sha", "autonomous": "aut", "baseline": "base"}


def duration_text(seconds: float) -> str:
    """``m:ss.s``, as the review shows times and lengths."""
    minutes, rest = divmod(round(max(seconds, 0.0), 1), 60.0)
    return f"{int(minutes)}:{rest:04.1f}"


def modes_text(entry: LibraryEntry) -> str:
    """Mode shares in a few characters: ``man 20% sha 20% aut 60%``."""
    return " ".join(f"{_SHORT.get(m, m)} {100 * share:.0f}%" for m, share in entry.modes.items()) or "–"


def _count(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def notable(entry: LibraryEntry) -> str:
    """Takeovers, e-stops and review labels, only those there are (a clean session says nothing)."""
    parts = []
    if takeovers := entry.events.get("takeover", 0):
        parts.append(_count(takeovers, "takeover"))
    if estops := entry.events.get("estop", 0):
        parts.append(_count(estops, "e-stop"))
    for kind, n in entry.labels.items():
        parts.append(f"{n} {kind}" if kind != "exclude" else f"{n} excluded")
    if entry.labels_problem:
        parts.append("⚠ labels unreadable")
    return ", ".join(parts)


def _json_dict(text: str | None) -> dict[str, int]:
    try:
        parsed = json.loads(text) if text else {}
    except ValueError:
        return {}
    if not isinstance(parsed, dict):
        return {}
    return {str(k): int(v) for k, v in parsed.items() if isinstance(v, int)}


def _age_s(path: str) -> float:
    try:
        return max(time.time() - os.path.getmtime(path), 0.0)
    except OSError:
        return math.inf


def _size(path: str) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


__all__ = ["LibraryEntry", "duration_text", "list_entry", "modes_text", "notable", "scan_library"]
