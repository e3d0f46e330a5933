"""The files of a LeRobot dataset being written: each as ``NAME.partial`` until the commit renames it.

:mod:`app.interop.lerobot` decides what goes where; this module only writes: the frames into data
files that roll over at the size limit, the episodes table, ``tasks.parquet`` and the JSON files
(``fsync``ed, so the rename that commits them never publishes a file the disk does not hold).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from app.interop import lerobot_layout as layout

MB = 1024 * 1024


class DataFiles:
    """Frames into ``data/chunk-C/file-F.parquet.partial``, a new file past the size limit."""

    def __init__(self, root: Path, first: tuple[int, int], schema: Any, limit_mb: float) -> None:
        self.root, self.schema, self.current, self.limit = root, schema, first, limit_mb * MB
        self.writer: Any = None
        self.frames_in_file = 0
        self.partials: list[Path] = []

    def _path(self) -> Path:
        chunk, file = self.current
        return self.root / (layout.DATA_PATH.format(chunk_index=chunk, file_index=file) + layout.PARTIAL)

    def write(self, table: Any) -> tuple[int, int]:
        """Write one episode; returns the (chunk, file) it went into."""
        import pyarrow.parquet as pq

        if self.writer is not None:
            size = self._path().stat().st_size
            if size + size / self.frames_in_file * table.num_rows >= self.limit:
                self.close()
                self.current = layout.next_file(*self.current)
        if self.writer is None:
            path = self._path()
            path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = pq.ParquetWriter(path, self.schema, compression="zstd")
            self.partials.append(path)
            self.frames_in_file = 0
        self.writer.write_table(table, row_group_size=64 * 1024)
        self.frames_in_file += table.num_rows
        return self.current

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def write_episode_rows(root: Path, rows: list[dict[str, Any]], where: tuple[int, int]) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = root / (layout.EPISODES_PATH.format(chunk_index=where[0], file_index=where[1]) + layout.PARTIAL)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows, schema=episode_schema(rows)), path)
    return path


def episode_schema(rows: list[dict[str, Any]]) -> Any:
    """The episodes table's types: stats as float lists (count an int list), whatever a first row lacks."""
    import pyarrow as pa

    fields = []
    for name, value in rows[0].items():
        if name.startswith("stats/"):
            kind = pa.list_(pa.int64()) if name.endswith("/count") else pa.list_(pa.float64())
        elif name == "tasks":
            kind = pa.list_(pa.string())
        elif isinstance(value, bool):
            kind = pa.bool_()
        elif isinstance(value, int):
            kind = pa.int64()
        elif isinstance(value, float):
            kind = pa.float64()
        else:
            kind = pa.string()
        fields.append((name, kind))
    return pa.schema(fields)


def write_tasks(root: Path, tasks: list[str]) -> Path:
    import pyarrow.parquet as pq

    path = root / (layout.TASKS_PATH + layout.PARTIAL)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(layout.tasks_table(tasks), path)
    return path


def write_json(path: Path, content: dict[str, Any]) -> Path:
    partial = path.with_name(path.name + layout.PARTIAL)
    partial.parent.mkdir(parents=True, exist_ok=True)
    with open(partial, "w") as stream:
        stream.write(json.dumps(content, indent=2, allow_nan=False) + "\n")
        stream.flush()
        os.fsync(stream.fileno())
    return partial


__all__ = ["DataFiles", "write_episode_rows", "write_json", "write_tasks"]
