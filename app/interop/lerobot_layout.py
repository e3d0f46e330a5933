"""What a followme LeRobot dataset holds: LeRobot's v3.0 layout, its features, one session's frames.

The layout is the one LeRobot 0.4.4 reads (``lerobot.datasets.utils``)::

    meta/info.json                              codebase_version v3.0, counts, features, path templates
    meta/tasks.parquet                          a pandas frame: index = the task, column task_index
    meta/stats.json                             per feature: min max mean std count q01 q10 q50 q90 q99
    meta/episodes/chunk-000/file-000.parquet    one row per episode (indices, file, stats, followme/...)
    data/chunk-000/file-000.parquet             the frames, many episodes a file

Files are numbered ``chunk-{c:03d}/file-{f:03d}``: ``chunks_size`` (1000) files a chunk, a new data
file when the current one would pass ``data_files_size_in_mb`` (100). One episode is one followme
session, one frame one tick. The frame's columns (:func:`features`) are LeRobot's own
(``observation.state``, ``action``, the indices), followme's ``observation.state_valid`` and
``is_pair``, and every per-tick column of the review's CSV (:data:`app.review.columns.TICK_COLUMNS`)
under the same name. Their arrow types are those ``datasets.Features`` builds from ``info.json``
(``get_hf_features_from_features``): shape ``[1]`` a plain value, shape ``[k]`` a fixed-size list.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import numpy.typing as npt

from app.review.columns import TICK_COLUMNS
from recorder.arrays import SessionArrays
from recorder.labels import SessionLabels
from recorder.model import TICK_RATE_HZ, Mode

CODEBASE_VERSION = "v3.0"
FORMAT = "followme.lerobot"
"""``info.json``'s ``followme.format``: marks a dataset followme wrote (and may append to)."""
FORMAT_VERSION = 1
ROBOT_TYPE = "followme_wheelchair"
TASK = "follow the walking leader"
FPS = int(TICK_RATE_HZ)
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
PARTIAL = ".partial"
"""Suffix of a file being written: LeRobot globs ``*/*.parquet``, so it never sees one half done."""

STATE_NAMES = ["r1", "a1", "r2", "a2"]
ACTION_NAMES = ["v", "omega"]


def _scalar(dtype: str, **info: Any) -> dict[str, Any]:
    return {"dtype": dtype, "shape": [1], "names": None, **info}


def features() -> dict[str, dict[str, Any]]:
    """Every frame feature, as ``info.json`` lists it (dtype, shape, names; followme adds unit, meaning)."""
    out: dict[str, dict[str, Any]] = {
        "observation.state": {
            "dtype": "float32", "shape": [4], "names": STATE_NAMES, "unit": ["m", "rad", "m", "rad"],
            "meaning": "r1, a1, r2, a2: both radios' range and angle; 0 where invalid",
        },
        "observation.state_valid": {
            "dtype": "bool", "shape": [4], "names": STATE_NAMES,
            "meaning": "which of observation.state's four values are real readings",
        },
        "action": {
            "dtype": "float32", "shape": [2], "names": ACTION_NAMES, "unit": ["m/s", "rad/s"],
            "meaning": "the command to imitate: the operator's where a human drove, else what was applied",
        },
    }  # fmt: skip
    for column in TICK_COLUMNS:
        extra: dict[str, Any] = {"unit": column.unit, "meaning": column.meaning}
        if column.codes is not None:
            extra["codes"] = {str(k): v for k, v in column.codes.items()}
        if column.bits is not None:
            extra["bits"] = {str(k): v for k, v in column.bits.items()}
        out[column.name] = _scalar(column.dtype, **extra)
    out["is_pair"] = _scalar("bool", meaning="a training pair by followme's own rule (trainer.dataset)")
    out["next.done"] = _scalar("bool", meaning="the episode's last frame")
    out["timestamp"] = _scalar("float32", unit="s", meaning="seconds since the episode's first frame")
    for name in ("frame_index", "episode_index", "index", "task_index"):
        out[name] = _scalar("int64")
    return out


def arrow_schema(feats: dict[str, dict[str, Any]]) -> Any:
    """The data files' arrow schema: what ``datasets.Features`` expects of each feature."""
    import pyarrow as pa

    def arrow_type(feature: dict[str, Any]) -> Any:
        value = pa.bool_() if feature["dtype"] == "bool" else pa.from_numpy_dtype(np.dtype(feature["dtype"]))
        return value if list(feature["shape"]) == [1] else pa.list_(value, feature["shape"][0])

    return pa.schema([(name, arrow_type(feature)) for name, feature in feats.items()])


def state(arrays: SessionArrays) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """``observation.state`` (0 where invalid) and which of its values are real."""
    values = np.stack(
        [arrays.ranges[:, 0], arrays.aoas[:, 0], arrays.ranges[:, 1], arrays.aoas[:, 1]], axis=1
    )
    valid = np.stack(
        [arrays.range_valid[:, 0], arrays.aoa_valid[:, 0], arrays.range_valid[:, 1], arrays.aoa_valid[:, 1]],
        axis=1,
    ) & np.isfinite(values)
    return np.where(valid, values, 0.0).astype(np.float32), valid


def action(arrays: SessionArrays) -> npt.NDArray[np.float32]:
    """The command to imitate: the operator's where a human drove and it is known, else the applied."""
    human_drives = np.isin(arrays.mode, (Mode.MANUAL, Mode.SHADOW)) | arrays.intervention
    human = arrays.human_valid & np.isfinite(arrays.human).all(axis=1)
    chosen = np.where((human_drives & human)[:, None], arrays.human, arrays.applied)
    return np.nan_to_num(chosen).astype(np.float32)


def frame_columns(
    arrays: SessionArrays,
    labels: SessionLabels,
    pairs: npt.NDArray[np.bool_],
    *,
    episode: int,
    first_index: int,
) -> dict[str, npt.NDArray[Any]]:
    """One session's frames, feature by feature (numpy; a vector feature is frames x elements)."""
    n = len(arrays)
    observation, valid = state(arrays)
    out: dict[str, npt.NDArray[Any]] = {
        "observation.state": observation,
        "observation.state_valid": valid,
        "action": action(arrays),
    }
    for column in TICK_COLUMNS:
        out[column.name] = column.values(arrays, labels)
    out["is_pair"] = pairs
    out["next.done"] = np.arange(n) == n - 1
    out["timestamp"] = arrays.t.astype(np.float32)
    out["frame_index"] = np.arange(n, dtype=np.int64)
    out["episode_index"] = np.full(n, episode, dtype=np.int64)
    out["index"] = np.arange(first_index, first_index + n, dtype=np.int64)
    out["task_index"] = np.zeros(n, dtype=np.int64)
    return out


def frames_table(columns: dict[str, npt.NDArray[Any]], schema: Any) -> Any:
    """The frames as an arrow table of ``schema`` (fixed-size lists built from flat buffers, no copies)."""
    import pyarrow as pa

    arrays = []
    for field in schema:
        values = columns[field.name]
        if pa.types.is_fixed_size_list(field.type):
            flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=field.type.value_type)
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, field.type.list_size))
        else:
            arrays.append(pa.array(values, type=field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def tasks_table(tasks: list[str]) -> Any:
    """``meta/tasks.parquet``: what ``pandas.read_parquet`` reads as a frame indexed by the task.

    Written with pyarrow and the pandas metadata pandas itself writes (``index_columns``), so followme
    needs no pandas; LeRobot looks tasks up with ``tasks.loc[task]`` and ``tasks.iloc[i].name``."""
    import pyarrow as pa

    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [
            {"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
             "metadata": {"encoding": "UTF-8"}}
        ],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
             "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
             "metadata": None},
        ],
        "creator": {"library": "followme", "version": str(FORMAT_VERSION)},
        "pandas_version": "2.2.0",
    }  # fmt: skip
    schema = pa.schema([("task_index", pa.int64()), ("task", pa.string())]).with_metadata(
        {"pandas": json.dumps(pandas_meta)}
    )
    return pa.table({"task_index": list(range(len(tasks))), "task": tasks}, schema=schema)


def info_json(
    feats: dict[str, dict[str, Any]],
    *,
    episodes: int,
    frames: int,
    tasks: int,
    inputs: str,
    data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
) -> dict[str, Any]:
    """``meta/info.json``: LeRobot's keys, and followme's own under ``followme``."""
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": data_files_size_in_mb,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": FPS,
        "splits": {"train": f"0:{episodes}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": feats,
        "followme": {"format": FORMAT, "version": FORMAT_VERSION, "inputs": inputs},
    }


def next_file(chunk: int, file: int) -> tuple[int, int]:
    """The file after ``chunk-{chunk}/file-{file}``: ``CHUNKS_SIZE`` files a chunk."""
    return (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)


__all__ = [
    "CODEBASE_VERSION",
    "DATA_PATH",
    "EPISODES_PATH",
    "FORMAT",
    "TASK",
    "arrow_schema",
    "features",
    "frame_columns",
    "frames_table",
    "info_json",
    "next_file",
    "tasks_table",
]
