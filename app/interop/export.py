"""Datasets out: ``followme export SESSION.mcap... --format {lerobot,rosbag2,csv} --out PATH``.

- **lerobot**: a LeRobot-style dataset (its v2 layout): ``meta/info.json`` (fps, features, counts,
  the path templates), ``meta/episodes.jsonl`` and ``meta/tasks.jsonl``, ``meta/stats.json`` and one
  parquet file per session under ``data/chunk-000/``. One episode per session, one frame per tick:
  ``observation.state`` = ``(r1, a1, r2, a2)`` (m, rad; 0 where invalid, with
  ``observation.state_valid`` saying which are real), ``action`` = the command to imitate on that tick
  (the operator's where a human drove, else what was applied), ``timestamp``, ``frame_index``,
  ``episode_index``, ``index``, ``task_index``, ``next.done``, and ``is_pair``: the trainer's own rule
  for a training pair (``trainer.dataset``, review labels included), so a LeRobot policy can train on
  exactly what followme trains on (with ``--inputs R`` for a range-only session, as for training).
- **rosbag2**: one rosbag2 directory per session written with rosbags' ``Writer`` (MCAP storage, the
  message definitions inside, so ``ros2 bag play`` and rosbags read the followme types), every topic
  (an empty one too) copied message for message, the session's metadata in ``metadata.yaml``'s
  ``custom_data`` (``followme.<key>``).
- **csv**: one CSV per session, the review's aligned ticks (``app.review.export.ticks_csv``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from recorder.arrays import SessionArrays
from recorder.model import TICK_RATE_HZ
from recorder.reader import read_session

FORMATS = ("lerobot", "rosbag2", "csv")
TASK = "follow the walking leader"
CHUNK_SIZE = 1000
DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"


@dataclass
class ExportReport:
    format: str
    out: str
    sessions: int = 0
    frames: int = 0
    files: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "format": self.format,
            "out": self.out,
            "sessions": self.sessions,
            "frames": self.frames,
            "files": self.files,
        }


def export(
    sessions: Sequence[str | os.PathLike[str]], fmt: str, out: str | os.PathLike[str], *, inputs: str = "RA"
) -> ExportReport:
    """Write ``sessions`` as ``fmt`` into the new (or empty) folder ``out``.

    Every session is read first, so a bad one stops the export before anything is written.
    ``inputs`` is the input set whose usable observations make a training pair (``lerobot``'s
    ``is_pair``), as for ``followme train --inputs``.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {', '.join(FORMATS)}")
    target = Path(out)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise FileExistsError(f"{target}: exists and is not an empty folder; export into a new folder")
    loaded = [read_session(s, strict=fmt == "rosbag2") for s in sessions]
    target.mkdir(parents=True, exist_ok=True)
    report = ExportReport(fmt, str(target))
    if fmt == "lerobot":
        _lerobot(sessions, loaded, target, report, inputs)
    elif fmt == "rosbag2":
        _rosbag2(sessions, loaded, target, report)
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


def _csv(
    sessions: Sequence[str | os.PathLike[str]],
    loaded: list[SessionArrays],
    target: Path,
    report: ExportReport,
) -> None:
    from app.review.export import ticks_csv
    from recorder.labels import load_labels

    used: set[str] = set()
    for session, arrays in zip(sessions, loaded, strict=True):
        path = target / f"{_stem(session, used)}.csv"
        path.write_bytes(ticks_csv(arrays, load_labels(session)))
        report.files.append(str(path))
        report.sessions += 1
        report.frames += len(arrays)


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
    sessions: Sequence[str | os.PathLike[str]],
    loaded: list[SessionArrays],
    target: Path,
    report: ExportReport,
    inputs: str,
) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from trainer.dataset import DatasetConfig

    (target / "meta").mkdir()
    episodes, states, actions = [], [], []
    index = 0
    config = DatasetConfig(inputs=inputs)  # type: ignore[arg-type]
    for episode, (session, arrays) in enumerate(zip(sessions, loaded, strict=True)):
        n = len(arrays)
        state, valid = _state(arrays)
        action = _action(arrays)
        table = pa.table(
            {
                "observation.state": pa.array(list(state), type=pa.list_(pa.float32(), 4)),
                "observation.state_valid": pa.array(list(valid), type=pa.list_(pa.bool_(), 4)),
                "action": pa.array(list(action), type=pa.list_(pa.float32(), 2)),
                "timestamp": pa.array(arrays.t.astype(np.float32)),
                "frame_index": pa.array(np.arange(n, dtype=np.int64)),
                "episode_index": pa.array(np.full(n, episode, dtype=np.int64)),
                "index": pa.array(np.arange(index, index + n, dtype=np.int64)),
                "task_index": pa.array(np.zeros(n, dtype=np.int64)),
                "next.done": pa.array(np.arange(n) == n - 1),
                "is_pair": pa.array(_pairs(arrays, config)),
            }
        )
        path = target / DATA_PATH.format(episode_chunk=episode // CHUNK_SIZE, episode_index=episode)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path)
        report.files.append(str(path))
        episodes.append(
            {"episode_index": episode, "tasks": [TASK], "length": n, "source": os.fspath(session)}
        )
        states.append(np.where(valid, state, np.nan))
        actions.append(action)
        index += n
    _write_meta(target, episodes, index, states, actions)
    report.sessions = len(episodes)
    report.frames = index


def _pairs(arrays: SessionArrays, config: Any) -> np.ndarray:
    """Per tick: a training pair, by the trainer's own code (``trainer.dataset.session_data``)."""
    from trainer.dataset import session_data, session_labels
    from trainer.errors import DatasetError

    session_labels(arrays)  # a damaged labels file stops the export, as it stops training
    pairs = np.zeros(len(arrays), dtype=bool)
    with contextlib.suppress(DatasetError):  # no usable radio data for these inputs at all: no pairs
        pairs[session_data(arrays, config).rows] = True
    return pairs


def _state(arrays: SessionArrays) -> tuple[np.ndarray, np.ndarray]:
    values = np.stack(
        [arrays.ranges[:, 0], arrays.aoas[:, 0], arrays.ranges[:, 1], arrays.aoas[:, 1]], axis=1
    )
    valid = np.stack(
        [arrays.range_valid[:, 0], arrays.aoa_valid[:, 0], arrays.range_valid[:, 1], arrays.aoa_valid[:, 1]],
        axis=1,
    ) & np.isfinite(values)
    return np.where(valid, values, 0.0).astype(np.float32), valid


def _action(arrays: SessionArrays) -> np.ndarray:
    from recorder.model import Mode

    human_drives = np.isin(arrays.mode, (Mode.MANUAL, Mode.SHADOW)) | arrays.intervention
    human = arrays.human_valid & np.isfinite(arrays.human).all(axis=1)
    action = np.where((human_drives & human)[:, None], arrays.human, arrays.applied)
    return np.nan_to_num(action).astype(np.float32)


def _stats(values: np.ndarray) -> dict[str, list[float | None]]:
    """Per column over its real values (NaN marks an invalid reading); ``None`` for a column with none."""

    def column(reduce: Any) -> list[float | None]:
        out: list[float | None] = []
        for k in range(values.shape[1]):
            real = values[:, k][np.isfinite(values[:, k])]
            out.append(float(reduce(real)) if len(real) else None)
        return out

    return {"mean": column(np.mean), "std": column(np.std), "min": column(np.min), "max": column(np.max)}


def _write_meta(
    target: Path,
    episodes: list[dict[str, Any]],
    frames: int,
    states: list[np.ndarray],
    actions: list[np.ndarray],
) -> None:
    info = {
        "codebase_version": "v2.0",
        "robot_type": "followme_wheelchair",
        "fps": int(TICK_RATE_HZ),
        "total_episodes": len(episodes),
        "total_frames": frames,
        "total_tasks": 1,
        "total_chunks": max(1, math.ceil(len(episodes) / CHUNK_SIZE)),
        "chunks_size": CHUNK_SIZE,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH,
        "features": {
            "observation.state": {"dtype": "float32", "shape": [4], "names": ["r1", "a1", "r2", "a2"]},
            "observation.state_valid": {"dtype": "bool", "shape": [4], "names": ["r1", "a1", "r2", "a2"]},
            "action": {"dtype": "float32", "shape": [2], "names": ["v", "omega"]},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
            "next.done": {"dtype": "bool", "shape": [1], "names": None},
            "is_pair": {"dtype": "bool", "shape": [1], "names": None},
        },
        "units": {"observation.state": ["m", "rad", "m", "rad"], "action": ["m/s", "rad/s"]},
    }
    meta = target / "meta"
    (meta / "info.json").write_text(json.dumps(info, indent=2) + "\n")
    (meta / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in episodes))
    (meta / "tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": TASK}) + "\n")
    stats = {
        "observation.state": _stats(np.concatenate(states) if states else np.zeros((0, 4))),
        "action": _stats(np.concatenate(actions) if actions else np.zeros((0, 2))),
    }
    (meta / "stats.json").write_text(json.dumps(stats, indent=2, allow_nan=False, default=_finite) + "\n")


def _finite(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


__all__ = ["FORMATS", "ExportReport", "export"]
