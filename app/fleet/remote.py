"""Reading sessions and checkpoints at ``s3://`` paths: a bounded local cache, range-read summaries,
and the resolution of prefixes through the fleet index.

- **Whole files** (a session to train on or review, a checkpoint to load) are downloaded once into a
  content-addressed cache (``~/.cache/followme/objects``, or ``FOLLOWME_CACHE_DIR``), named by the
  SHA-256 the sync stored in the object's metadata (else its ETag), so a repeated read costs one
  ``HEAD``. The cache is bounded (``FOLLOWME_CACHE_MAX_BYTES``, default 5 GB): the least recently
  used files go first.
- **Summaries** (``followme info s3://…``) are read with HTTP range requests through
  :class:`RangeFile`, a seekable file over the object: the MCAP footer, summary section and metadata
  records, a few hundred kilobytes of a session of any length.
- **Prefixes** (``s3://BUCKET/PREFIX``) name every session the fleet index at that prefix lists,
  selected by ``--chair``, ``--since`` and ``--min-interventions`` (:class:`app.fleet.index.IndexFilter`).
"""

from __future__ import annotations

import hashlib
import io
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.fleet.index import FleetEntry, IndexFilter, load_index
from app.fleet.objectstore import ObjectStoreError, S3Location, error_code, error_text, is_s3, s3_client

if TYPE_CHECKING:
    from app.review.library import LibraryEntry

DEFAULT_CACHE_MAX_BYTES = 5 * 1024**3
RANGE_BLOCK = 32 * 1024


def cache_dir() -> Path:
    return Path(os.environ.get("FOLLOWME_CACHE_DIR") or Path.home() / ".cache" / "followme" / "objects")


class ObjectCache:
    """Objects by content, in a folder, at most ``max_bytes`` in all (least recently used go first)."""

    def __init__(self, folder: Path | None = None, max_bytes: int | None = None, client: Any = None) -> None:
        self.folder = folder or cache_dir()
        env_max = os.environ.get("FOLLOWME_CACHE_MAX_BYTES")
        self.max_bytes = max_bytes if max_bytes is not None else int(env_max or DEFAULT_CACHE_MAX_BYTES)
        self.client = client if client is not None else s3_client()
        self.downloads = 0
        """Objects fetched whole by this cache (a hit costs a ``HEAD`` only)."""

    def fetch(self, bucket: str, key: str, suffix: str = "") -> Path:
        """A local file with the object's bytes (downloaded unless the cache holds its content)."""
        try:
            head = self.client.head_object(Bucket=bucket, Key=key)
        except Exception as exc:
            raise _missing(exc, bucket, key) from exc
        content = head.get("Metadata", {}).get("sha256") or "etag-" + str(head["ETag"]).strip('"')
        path = self.folder / f"{content}{suffix}"
        if path.exists():
            os.utime(path)  # most recently used
            return path
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
        try:
            self.client.download_file(bucket, key, str(tmp))
        except Exception as exc:
            tmp.unlink(missing_ok=True)
            raise ObjectStoreError(error_text(exc, f"cannot download s3://{bucket}/{key}")) from exc
        tmp.replace(path)
        self.downloads += 1
        self._evict(keep=path)
        return path

    def _evict(self, keep: Path) -> None:
        files = [p for p in self.folder.iterdir() if p.is_file() and not p.name.startswith(".")]
        total = sum(p.stat().st_size for p in files)
        for path in sorted(files, key=lambda p: p.stat().st_mtime):
            if total <= self.max_bytes:
                break
            if path != keep:
                total -= path.stat().st_size
                path.unlink(missing_ok=True)


def _missing(exc: BaseException, bucket: str, key: str) -> BaseException:
    if error_code(exc) in ("404", "NoSuchKey", "NotFound"):
        return FileNotFoundError(f"s3://{bucket}/{key}: no such object")
    return ObjectStoreError(error_text(exc, f"cannot read s3://{bucket}/{key}"))


class RangeFile(io.RawIOBase):
    """A read-only, seekable file over one object, each read a range request (wrap it in a buffer)."""

    def __init__(self, client: Any, bucket: str, key: str) -> None:
        super().__init__()
        self.client, self.bucket, self.key = client, bucket, key
        try:
            self.size = int(client.head_object(Bucket=bucket, Key=key)["ContentLength"])
        except Exception as exc:
            raise _missing(exc, bucket, key) from exc
        self.position = 0
        self.requests = 0
        self.bytes_read = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self.position, io.SEEK_END: self.size}[whence]
        self.position = max(0, base + offset)
        return self.position

    def tell(self) -> int:
        return self.position

    def readinto(self, buffer: Any) -> int:
        want = min(len(buffer), self.size - self.position)
        if want <= 0:
            return 0
        end = self.position + want - 1
        response = self.client.get_object(
            Bucket=self.bucket, Key=self.key, Range=f"bytes={self.position}-{end}"
        )
        data = response["Body"].read()
        buffer[: len(data)] = data
        self.position += len(data)
        self.requests += 1
        self.bytes_read += len(data)
        return len(data)


def open_ranged(url: str, client: Any = None) -> tuple[io.BufferedReader, RangeFile]:
    """``url`` as a buffered, seekable stream of range requests (and the raw file, for its counters)."""
    location = S3Location.parse(url)
    raw = RangeFile(client if client is not None else s3_client(), location.bucket, location.prefix)
    return io.BufferedReader(raw, buffer_size=RANGE_BLOCK), raw


def index_entries(url: str, selection: IndexFilter | None = None, client: Any = None) -> list[FleetEntry]:
    """The sessions the fleet index at ``url`` lists, selected (oldest first)."""
    location = S3Location.parse(url)
    entries, etag = load_index(client if client is not None else s3_client(), location)
    if etag is None:
        raise FileNotFoundError(f"{location.url()}: no fleet index there (followme sync writes it)")
    chosen = [e for e in entries if selection is None or selection(e)]
    return sorted(chosen, key=lambda e: (e.start or "", e.key))


def library_entries(url: str, client: Any = None, selection: IndexFilter | None = None) -> list[LibraryEntry]:
    """The review library's entries for the fleet at ``url``, from its index alone."""
    from app.review.library import LibraryEntry

    location = S3Location.parse(url)
    return [
        LibraryEntry(
            path=location.url(e.key),
            status="ok",
            file_size=e.size,
            name=e.name,
            chair_id=e.chair_id,
            start=e.start,
            duration_s=e.duration_s,
            ticks=e.ticks,
            modes=e.modes,
            intervention_ticks=e.intervention_ticks,
            events=e.events,
            policy=e.policy,
            source=e.source,
            labels=e.labels,
        )
        for e in index_entries(url, selection, client)
    ]


def local_sessions(
    items: Sequence[str | os.PathLike[str]],
    selection: IndexFilter | None = None,
    cache: ObjectCache | None = None,
) -> list[Path]:
    """Local files for sessions given as local paths, ``s3://…/NAME.mcap`` objects or ``s3://`` prefixes.

    A prefix expands to the sessions its fleet index lists (``selection`` applied); each remote session
    comes with its labels sidecar beside it in the cache, named as training and review expect.
    """
    out: list[Path] = []
    store = cache
    for item in items:
        text = os.fspath(item)
        if not is_s3(text):
            out.append(Path(text))
            continue
        store = store or ObjectCache()
        location = S3Location.parse(text)
        if text.endswith(".mcap"):
            out.append(_session_copy(store, location.bucket, location.prefix, ""))
            continue
        for entry in index_entries(text, selection, store.client):
            out.append(_session_copy(store, location.bucket, entry.key, entry.labels_key))
    return out


def _session_copy(store: ObjectCache, bucket: str, key: str, labels_key: str) -> Path:
    """The session under its own name in a per-object folder of the cache (labels beside it)."""
    blob = store.fetch(bucket, key, ".mcap")
    folder = store.folder / "named" / blob.stem
    folder.mkdir(parents=True, exist_ok=True)
    named = folder / Path(key).name
    if not named.exists():
        os.link(blob, named)  # the same bytes under the session's name, no second copy
    labels = named.with_name(named.stem + ".labels.json")
    if labels_key:
        labels.write_bytes(store.fetch(bucket, labels_key, ".json").read_bytes())
    else:
        labels.unlink(missing_ok=True)
    return named


def local_checkpoint(url: str, cache: ObjectCache | None = None) -> Path:
    """A local folder holding the checkpoint folder at ``url`` (each file through the cache)."""
    store = cache or ObjectCache()
    location = S3Location.parse(url)
    prefix = location.prefix.rstrip("/") + "/"
    objects: list[tuple[str, str]] = []
    for page in store.client.get_paginator("list_objects_v2").paginate(Bucket=location.bucket, Prefix=prefix):
        objects += [(item["Key"], str(item["ETag"])) for item in page.get("Contents", [])]
    if not objects:
        raise FileNotFoundError(f"{url}: no checkpoint there (no objects under it)")
    stamp = hashlib.sha256(repr(sorted(objects)).encode()).hexdigest()[:16]
    folder = store.folder / "checkpoints" / f"{Path(location.prefix).name}-{stamp}"
    for key, _ in objects:
        target = folder / key[len(prefix) :]
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(store.fetch(location.bucket, key).read_bytes())
    os.utime(folder, (time.time(), time.time()))
    return folder


__all__ = [
    "ObjectCache",
    "RangeFile",
    "cache_dir",
    "index_entries",
    "library_entries",
    "local_checkpoint",
    "local_sessions",
    "open_ranged",
]
