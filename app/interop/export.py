"""Datasets out: ``followme export SESSION.mcap... --format {lerobot,rosbag2,foxglove,csv} --out PATH``.

- **lerobot**: a LeRobot dataset in the v3.0 layout LeRobot reads today (:mod:`app.interop.lerobot`,
  :mod:`app.interop.lerobot_layout`), one episode per session, one frame per tick:
  ``observation.state`` = ``(r1, a1, r2, a2)``, ``action`` = the command to imitate, LeRobot's indices,
  ``is_pair`` (the trainer's own rule, review labels included, for ``--inputs``) and every per-tick
  column of the review's CSV under the same name. ``append=True`` adds sessions to a dataset followme
  wrote before.
- **rosbag2**: one rosbag2 directory per session written with rosbags' ``Writer`` (MCAP storage, the
  message definitions inside, so ``ros2 bag play`` and rosbags read the followme types), every topic
  (an empty one too) copied message for message, the session's metadata in ``metadata.yaml``'s
  ``custom_data`` (``followme.<key>``).
- **foxglove**: one copy per session that opens ready in Foxglove, every record of the session plus
  the 3D scene (:mod:`app.interop.foxglove_export`).
- **csv**: one CSV per session, the review's aligned ticks (``app.review.export.ticks_csv``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from recorder.arrays import SessionArrays
from recorder.reader import read_session

FORMATS = ("lerobot", "rosbag2", "foxglove", "csv")


@dataclass
class ExportReport:
    format: str
    out: str
    sessions: int = 0
    frames: int = 0
    files: list[str] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    """lerobot: sessions left out (already in the dataset), each with the reason."""
    removed: list[str] = field(default_factory=list)
    """lerobot, append: leftovers of an interrupted earlier append, removed."""
    total_episodes: int = 0
    total_frames: int = 0

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": self.format,
            "out": self.out,
            "sessions": self.sessions,
            "frames": self.frames,
            "files": self.files,
        }
        if self.format == "lerobot":
            out |= {
                "skipped": self.skipped,
                "removed": self.removed,
                "total_episodes": self.total_episodes,
                "total_frames": self.total_frames,
            }
        return out


def export(
    sessions: Sequence[str | os.PathLike[str]],
    fmt: str,
    out: str | os.PathLike[str],
    *,
    inputs: str = "RA",
    append: bool = False,
) -> ExportReport:
    """Write ``sessions`` as ``fmt`` into the new (or empty) folder ``out``.

    Every session is read first, so a bad one stops the export before anything is written.
    ``inputs`` is the input set whose usable observations make a training pair (``lerobot``'s
    ``is_pair``), as for ``followme train --inputs``. ``append`` (lerobot only) adds the sessions to
    the followme dataset in ``out`` instead (:func:`app.interop.lerobot.write_lerobot`).
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {', '.join(FORMATS)}")
    if append and fmt != "lerobot":
        raise ValueError(f"--append adds to a LeRobot dataset; it does not go with --format {fmt}")
    target = Path(out)
    if append and target.exists() and not target.is_dir():
        raise FileExistsError(f"{target}: exists and is not a folder")
    if not append and target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise FileExistsError(f"{target}: exists and is not an empty folder; export into a new folder")
    report = ExportReport(fmt, str(target))
    if fmt == "lerobot":
        _lerobot(sessions, target, report, inputs, append)
        return report
    loaded = [read_session(s, strict=fmt in ("rosbag2", "foxglove")) for s in sessions]
    target.mkdir(parents=True, exist_ok=True)
    if fmt == "rosbag2":
        _rosbag2(sessions, loaded, target, report)
    elif fmt == "foxglove":
        _foxglove(sessions, loaded, target, report)
    else:
        _csv(sessions, loaded, target, report)
    return report


def _stem(path: str | os.PathLike[str], used: set[str]) -> str:
    stem, n = Path(path).stem, 1
    while stem in used:
        n += 1
        stem = f"{Path(path).stem}-{n}"
    used.add(stem)
    return stem


def _file_each(
    sessions: Sequence[str | os.PathLike[str]],
    loaded: list[SessionArrays],
    target: Path,
    report: ExportReport,
    *,
    suffix: str,
    write: Callable[[str | os.PathLike[str], SessionArrays, Path], object],
) -> None:
    """One file ``<session stem><suffix>`` per session, written by ``write(session, arrays, path)``."""
    used: set[str] = set()
    for session, arrays in zip(sessions, loaded, strict=True):
        path = target / f"{_stem(session, used)}{suffix}"
        write(session, arrays, path)
        report.files.append(str(path))
        report.sessions += 1
        report.frames += len(arrays)


def _foxglove(
    sessions: Sequence[str | os.PathLike[str]],
    loaded: list[SessionArrays],
    target: Path,
    report: ExportReport,
) -> None:
    from app.interop.foxglove_export import write_foxglove_copy

    _file_each(sessions, loaded, target, report, suffix=".foxglove.mcap", write=write_foxglove_copy)


def _csv(
    sessions: Sequence[str | os.PathLike[str]],
    loaded: list[SessionArrays],
    target: Path,
    report: ExportReport,
) -> None:
    from app.review.export import ticks_csv
    from recorder.labels import load_labels

    def write(session: str | os.PathLike[str], arrays: SessionArrays, path: Path) -> None:
        path.write_bytes(ticks_csv(arrays, load_labels(session)))

    _file_each(sessions, loaded, target, report, suffix=".csv", write=write)


def _rosbag2(
    sessions: Sequence[str | os.PathLike[str]],
    loaded: list[SessionArrays],
    target: Path,
    report: ExportReport,
) -> None:
    from mcap.reader import make_reader
    from rosbags.rosbag2 import StoragePlugin, Writer

    from recorder.schemas import typestore

    store = typestore()
    used: set[str] = set()
    for session, arrays in zip(sessions, loaded, strict=True):
        bag = target / _stem(session, used)
        messages = 0
        with (
            open(session, "rb") as stream,
            Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as writer,
        ):
            reader = make_reader(stream)
            summary = reader.get_summary()
            connections: dict[int, Any] = {}
            if summary is not None:
                for channel in sorted(summary.channels.values(), key=lambda c: c.id):  # empty topics too
                    schema = summary.schemas.get(channel.schema_id)
                    if schema is not None:  # a channel without a schema is no ROS topic
                        connections[channel.id] = writer.add_connection(
                            channel.topic, schema.name, typestore=store
                        )
            for key, value in arrays.metadata.items():  # how the session was made, in metadata.yaml
                writer.set_custom_data(f"followme.{key}", value)
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                if channel.id in connections:
                    writer.write(connections[channel.id], message.log_time, message.data)
                    messages += 1
        report.files.append(str(bag))
        report.sessions += 1
        report.frames += messages


def _lerobot(
    sessions: Sequence[str | os.PathLike[str]], target: Path, report: ExportReport, inputs: str, append: bool
) -> None:
    from app.interop.lerobot import write_lerobot

    done = write_lerobot(sessions, target, inputs=inputs, append=append)
    report.sessions, report.frames, report.files = done.episodes, done.frames, done.files
    report.skipped, report.removed = done.skipped, done.removed
    report.total_episodes, report.total_frames = done.total_episodes, done.total_frames


__all__ = ["FORMATS", "ExportReport", "export"]
