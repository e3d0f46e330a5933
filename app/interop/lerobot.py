"""Sessions into a LeRobot v3.0 dataset: a new one, or appended to one followme wrote before.

One session becomes one episode (:mod:`app.interop.lerobot_layout` says what a frame holds). Both
writing and appending go the same way, so that LeRobot never sees a dataset half written:

1. everything is read and checked first: the dataset (on ``append``: a followme v3.0 dataset with the
   same features and ``--inputs``), every session, its labels; a session already in the dataset (same
   content hash or session id) is skipped and reported;
2. new data files and one new episodes-meta file are written after the existing ones (as LeRobot does
   when it resumes recording), each as ``NAME.parquet.partial``, which LeRobot's ``*/*.parquet`` glob
   does not see; the stats are re-aggregated from every episode's stats;
3. the commit renames them into place, then ``stats.json``, then ``info.json`` last (written to a
   temporary file and renamed, atomic on POSIX). ``info.json``'s counts are what LeRobot indexes by,
   so until that last rename the dataset reads as it was.

A failure before the commit removes the partial files; one inside it (a crash between two renames)
leaves files no committed episode refers to, which the next append removes before it writes.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from app.interop import lerobot_files as files
from app.interop import lerobot_layout as layout
from app.interop import lerobot_stats as stats
from recorder.arrays import SessionArrays
from recorder.info import file_sha256
from recorder.labels import SessionLabels
from recorder.reader import read_session


class LeRobotDatasetError(ValueError):
    """The folder cannot take this export: not a followme v3.0 dataset, other features, ..."""

    def __init__(self, path: str | os.PathLike[str], cause: str) -> None:
        super().__init__(f"{os.fspath(path)}: {cause}")


@dataclass
class LeRobotReport:
    episodes: int = 0
    frames: int = 0
    files: list[str] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    """Sessions left out: ``{"session": path, "reason": ...}`` (already in the dataset, no ticks)."""
    removed: list[str] = field(default_factory=list)
    """Files of an interrupted earlier append that no committed episode referred to."""
    total_episodes: int = 0
    total_frames: int = 0


@dataclass
class _Session:
    path: str
    arrays: SessionArrays
    labels: SessionLabels
    content_hash: str
    session_id: str


def session_id(arrays: SessionArrays) -> str:
    """The recording's identity, kept by copies that differ in bytes (a recovered or re-written file).

    A hash of how it was made (``followme.session``, its notes aside: they can be edited later) and of
    its first tick's wall-clock stamp."""
    made = {k: v for k, v in sorted(arrays.metadata.items()) if k != "operator_notes"}
    first = int(arrays.stamp_ns[0]) if len(arrays) else 0
    return hashlib.sha256(json.dumps([made, first], sort_keys=True).encode()).hexdigest()[:16]


class _Dataset:
    """The dataset as committed: its info, episode rows (stats included) and next file numbers."""

    def __init__(self, root: Path, inputs: str, *, append: bool, data_file_mb: float) -> None:
        self.root = root
        self.data_file_mb = data_file_mb
        self.features = layout.features()
        self.inputs = inputs
        self.rows: list[dict[str, Any]] = []
        self.tasks = [layout.TASK]
        self.next_data = (0, 0)
        self.next_episodes = (0, 0)
        self.removed: list[str] = []
        if append and (root / layout.INFO_PATH).exists():
            self._open()
        elif append and root.exists() and any(root.iterdir()):
            raise LeRobotDatasetError(root, f"not a LeRobot dataset ({layout.INFO_PATH} is missing)")

    @property
    def frames(self) -> int:
        return int(self.rows[-1]["dataset_to_index"]) if self.rows else 0

    def _open(self) -> None:
        import pyarrow.parquet as pq

        try:
            info = json.loads((self.root / layout.INFO_PATH).read_text())
        except (OSError, ValueError) as exc:
            raise LeRobotDatasetError(self.root, f"{layout.INFO_PATH} cannot be read: {exc}") from None
        version = info.get("codebase_version")
        if version != layout.CODEBASE_VERSION:
            raise LeRobotDatasetError(
                self.root, f"a LeRobot {version} dataset; followme appends to {layout.CODEBASE_VERSION} only"
            )
        mark = info.get("followme") or {}
        if mark.get("format") != layout.FORMAT:
            raise LeRobotDatasetError(self.root, "not a dataset followme wrote (it appends only to its own)")
        stored = info.get("features", {})
        if stored != json.loads(json.dumps(self.features)):
            differ = sorted(set(stored) ^ set(self.features)) or sorted(
                k for k in self.features if stored.get(k) != self.features[k]
            )
            names = ", ".join(differ)
            raise LeRobotDatasetError(self.root, f"its features differ from this export's: {names}")
        if mark.get("inputs") != self.inputs:
            raise LeRobotDatasetError(
                self.root, f"its is_pair was made with --inputs {mark.get('inputs')}, not {self.inputs}"
            )
        total = int(info["total_episodes"])
        tables = sorted((self.root / "meta" / "episodes").glob("*/*.parquet"))
        rows = [row for path in tables for row in pq.read_table(path).to_pylist()]
        rows = sorted((r for r in rows if r["episode_index"] < total), key=lambda r: r["episode_index"])
        if [r["episode_index"] for r in rows] != list(range(total)):
            raise LeRobotDatasetError(self.root, f"its episodes table does not hold episodes 0..{total - 1}")
        self.rows = rows
        self.data_file_mb = float(info.get("data_files_size_in_mb", layout.DATA_FILES_SIZE_IN_MB))
        self.tasks = pq.read_table(self.root / layout.TASKS_PATH).column("task").to_pylist()
        self._remove_leftovers()
        if rows:
            last = rows[-1]
            self.next_data = layout.next_file(last["data/chunk_index"], last["data/file_index"])
            self.next_episodes = layout.next_file(
                last["meta/episodes/chunk_index"], last["meta/episodes/file_index"]
            )

    def _remove_leftovers(self) -> None:
        data = {layout.DATA_PATH.format(chunk_index=r["data/chunk_index"], file_index=r["data/file_index"])
                for r in self.rows}  # fmt: skip
        episodes = {
            layout.EPISODES_PATH.format(
                chunk_index=r["meta/episodes/chunk_index"], file_index=r["meta/episodes/file_index"]
            )
            for r in self.rows
        }
        for folder, keep in (("data", data), ("meta/episodes", episodes)):
            for path in sorted((self.root / folder).glob("*/*")):
                if path.is_file() and path.relative_to(self.root).as_posix() not in keep:
                    path.unlink()
                    self.removed.append(str(path))

    def known(self) -> tuple[set[str], set[str]]:
        return (
            {r.get("followme/content_hash", "") for r in self.rows},
            {r.get("followme/session_id", "") for r in self.rows},
        )


def write_lerobot(
    sessions: Sequence[str | os.PathLike[str]],
    target: Path,
    *,
    inputs: str = "RA",
    append: bool = False,
    data_files_size_in_mb: float = layout.DATA_FILES_SIZE_IN_MB,
) -> LeRobotReport:
    """Write ``sessions`` as a LeRobot v3.0 dataset in ``target``, or add them to the one there.

    ``data_files_size_in_mb``: a new data file starts where the current one would pass it (LeRobot's
    default, 100; an appended dataset keeps its own)."""
    dataset = _Dataset(target, inputs, append=append, data_file_mb=data_files_size_in_mb)
    report = LeRobotReport(removed=dataset.removed)
    fresh = _read_new(sessions, dataset, report)
    if not fresh and dataset.rows:  # nothing to add: the dataset stays as it is, byte for byte
        report.total_episodes, report.total_frames = len(dataset.rows), dataset.frames
        return report
    schema = layout.arrow_schema(dataset.features)
    data = files.DataFiles(target, dataset.next_data, schema, dataset.data_file_mb)
    partials: list[Path] = []
    try:
        new_rows = _write_episodes(fresh, dataset, data, schema, inputs)
        data.close()
        partials += data.partials
        if new_rows:
            partials.append(files.write_episode_rows(target, new_rows, dataset.next_episodes))
        rows = dataset.rows + new_rows
        partials.append(files.write_json(target / layout.STATS_PATH, _dataset_stats(rows, dataset.features)))
        if not (target / layout.TASKS_PATH).exists():
            partials.append(files.write_tasks(target, dataset.tasks))
        info = layout.info_json(
            dataset.features,
            episodes=len(rows),
            frames=int(rows[-1]["dataset_to_index"]) if rows else 0,
            tasks=len(dataset.tasks),
            inputs=inputs,
            data_files_size_in_mb=dataset.data_file_mb,
        )
        partials.append(files.write_json(target / layout.INFO_PATH, info))
    except BaseException:
        data.close()
        for path in {*partials, *data.partials}:
            path.unlink(missing_ok=True)
        raise
    for path in partials:  # the commit: info.json is the last
        final = path.with_name(path.name.removesuffix(layout.PARTIAL))
        path.replace(final)
        if final.suffix == ".parquet" and final.parent.parent.name == "data":
            report.files.append(str(final))
    report.episodes = len(new_rows)
    report.frames = sum(int(r["length"]) for r in new_rows)
    report.total_episodes, report.total_frames = len(rows), info["total_frames"]
    return report


def _read_new(
    sessions: Sequence[str | os.PathLike[str]], dataset: _Dataset, report: LeRobotReport
) -> list[_Session]:
    """Every session read and checked (a bad one stops everything); those already there left out."""
    from trainer.dataset import session_labels

    hashes, ids = dataset.known()
    fresh: list[_Session] = []
    for source in sessions:
        arrays = read_session(source)
        labels = session_labels(arrays)  # a damaged labels file stops the export, as it stops training
        item = _Session(os.fspath(source), arrays, labels, file_sha256(source), session_id(arrays))
        if item.content_hash in hashes or item.session_id in ids:
            same = "the same file" if item.content_hash in hashes else "the same session id"
            report.skipped.append({"session": item.path, "reason": f"already in the dataset ({same})"})
        elif len(arrays) == 0:
            report.skipped.append({"session": item.path, "reason": "no ticks"})
        else:
            fresh.append(item)
            hashes.add(item.content_hash)
            ids.add(item.session_id)
    return fresh


def _write_episodes(
    fresh: list[_Session], dataset: _Dataset, data: files.DataFiles, schema: Any, inputs: str
) -> list[dict[str, Any]]:
    from trainer.dataset import DatasetConfig

    config = DatasetConfig(inputs=inputs)  # type: ignore[arg-type]
    rows: list[dict[str, Any]] = []
    first_index = dataset.frames
    for session in fresh:
        episode = len(dataset.rows) + len(rows)
        pairs = pairs_of(session.arrays, config)
        columns = layout.frame_columns(
            session.arrays, session.labels, pairs, episode=episode, first_index=first_index
        )
        chunk, file = data.write(layout.frames_table(columns, schema))
        n = len(session.arrays)
        per_feature = {name: stats.feature_stats(values) for name, values in columns.items()}
        rows.append(
            {
                "episode_index": episode,
                "tasks": [layout.TASK],
                "length": n,
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": first_index,
                "dataset_to_index": first_index + n,
                "meta/episodes/chunk_index": dataset.next_episodes[0],
                "meta/episodes/file_index": dataset.next_episodes[1],
                **stats.stats_columns(dataset.features, per_feature),
                **_followme_columns(session, int(pairs.sum()), inputs),
            }
        )
        first_index += n
    return rows


def _followme_columns(session: _Session, pairs: int, inputs: str) -> dict[str, Any]:
    """followme's own per-episode columns: where the episode came from and what it holds."""
    meta = session.arrays.metadata
    try:
        hardware = json.loads(meta.get("hardware", "{}"))
    except ValueError:
        hardware = {}
    chair = "simulated" if meta.get("source") == "simulator" else str(hardware.get("base") or "")
    return {
        "followme/source_file": session.path,
        "followme/session_name": meta.get("session_name", Path(session.path).stem),
        "followme/session_id": session.session_id,
        "followme/content_hash": session.content_hash,
        "followme/created": meta.get("created", ""),
        "followme/source": meta.get("source", ""),
        "followme/scenario": meta.get("scenario", ""),
        "followme/controller": meta.get("controller", ""),
        "followme/chair": chair,
        "followme/duration_s": float(session.arrays.duration_s),
        "followme/truncated": bool(session.arrays.truncated),
        "followme/pairs": pairs,
        "followme/excluded_ticks": int(session.labels.excluded_mask(session.arrays.stamp_ns).sum()),
        "followme/inputs": inputs,
    }


def pairs_of(arrays: SessionArrays, config: Any) -> npt.NDArray[np.bool_]:
    """Per tick: a training pair, by the trainer's own code (``trainer.dataset.session_data``)."""
    import contextlib

    from trainer.dataset import session_data
    from trainer.errors import DatasetError

    pairs = np.zeros(len(arrays), dtype=bool)
    with contextlib.suppress(DatasetError):  # no usable radio data for these inputs at all: no pairs
        pairs[session_data(arrays, config).rows] = True
    return pairs


def _dataset_stats(rows: list[dict[str, Any]], features: dict[str, Any]) -> dict[str, Any]:
    per_episode = [stats.stats_from_columns(row, features) for row in rows]
    aggregated: dict[str, stats.Stats | None] = {
        name: stats.aggregate(episode[name] for episode in per_episode) for name in features
    }
    return stats.stats_json(aggregated)


__all__ = ["LeRobotDatasetError", "LeRobotReport", "pairs_of", "session_id", "write_lerobot"]
