"""``followme sync SESSIONS_DIR s3://BUCKET/PREFIX``: a chair's sessions, labels and policies to the fleet.

What ends up in the bucket::

    PREFIX/index.jsonl                              the fleet index (app.fleet.index)
    PREFIX/sessions/<chair_id>/<name>.mcap          each session (metadata: sha256, chair, recovered)
    PREFIX/sessions/<chair_id>/<name>.labels.json   its review labels, when it has some
    PREFIX/policies/<chair_id>/...                  the policies registry (index.json, checkpoints)

- **Idempotent.** Every file is known by its SHA-256 (cached in ``SESSIONS_DIR/.followme-sync.json``
  by size and modification time, so an unchanged folder is not read again). A session whose hash the
  index already holds is not sent; one that was uploaded by a sync killed before it updated the index
  is recognised by the hash in its object's metadata (one ``HEAD``) and only indexed.
- **Never half-visible.** Uploads go through boto3's transfer manager: an object appears only when
  the upload completes (multipart parts stay invisible until committed), and a killed sync's
  leftover parts for a key are aborted before that key is sent again. The index lists a session only
  after its object is complete.
- **Never a file being recorded.** A session that a recorder holds (its ``flock``,
  :func:`recorder.writer.being_recorded`), or that was written to in the last few seconds, is left for
  the next sync. A truncated file nobody holds (a crash) is recovered into a temporary copy, and the
  copy is uploaded, flagged ``recovered``; the local file is left exactly as it was.
- **Labels edited later are synced again** (their hash changed); nothing is deleted remotely unless
  ``delete=True``, and then only the sessions this folder synced (the entry's ``origin``) that are
  gone from it.
"""

from __future__ import annotations

import json
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from app.fleet.index import FleetEntry, load_index, update_index
from app.fleet.objectstore import ObjectStoreError, S3Location, error_code, error_text
from app.review.library import BEING_WRITTEN_S, LibraryEntry, list_entry
from recorder.info import file_sha256
from recorder.labels import LabelsError, labels_path, load_labels
from recorder.metadata import utc_now_iso
from recorder.writer import being_recorded

STATE_NAME = ".followme-sync.json"
INDEX_BATCH = 100
"""Sessions uploaded between two index updates (``--index-every``). A killed sync's uploads past the
last update are indexed by the next sync without being sent again; each update reads and writes the
whole index (5.8 MB for 10,000 sessions), so it is not done per session."""
UPLOAD_WORKERS = 8
"""Sessions synced at once: each is mostly waiting on the network (hashing and summaries are quick)."""


@dataclass
class SyncReport:
    """What a sync did, for the command's output (``as_dict`` for ``--json``)."""

    destination: str
    uploaded: list[str] = field(default_factory=list)
    indexed_only: list[str] = field(default_factory=list)
    """Complete objects a killed sync had uploaded and not indexed: indexed now, not sent again."""
    unchanged: int = 0
    recovered: list[str] = field(default_factory=list)
    recording: list[str] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    policies: int = 0
    deleted: list[str] = field(default_factory=list)
    bytes_sent: int = 0
    seconds: float = 0.0
    index_entries: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


class HashCache:
    """SHA-256 of local files by (size, mtime), and what was sent where, kept beside the sessions."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / STATE_NAME
        try:
            self._data: dict[str, Any] = json.loads(self.path.read_text())
        except (OSError, ValueError):
            self._data = {}
        self._data.setdefault("hashes", {})
        self._data.setdefault("sent", {})
        self._lock = threading.Lock()  # sync workers hash and mark files at once

    def sha256(self, path: Path) -> str:
        stat = path.stat()
        stamp = [stat.st_size, stat.st_mtime_ns]
        with self._lock:
            known = self._data["hashes"].get(str(path))
        if known is not None and known[:2] == stamp:
            return str(known[2])
        digest = file_sha256(path)
        with self._lock:
            self._data["hashes"][str(path)] = [*stamp, digest]
        return digest

    def sent(self, destination: str, key: str) -> str:
        """The local hash whose upload ``key`` holds (the source's, for a recovered copy)."""
        return str(self._data["sent"].get(destination, {}).get(key, ""))

    def mark_sent(self, destination: str, key: str, local_sha: str) -> None:
        with self._lock:
            self._data["sent"].setdefault(destination, {})[key] = local_sha

    def save(self) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        with self._lock:
            text = json.dumps(self._data, indent=1)
        tmp.write_text(text)
        tmp.replace(self.path)


class FleetSync:
    """One sync of a sessions folder (and a policies folder) into ``location``."""

    def __init__(
        self,
        client: Any,
        location: S3Location,
        sessions: Path,
        *,
        policies: Path | None = None,
        delete: bool = False,
        progress: Callable[[str], None] | None = None,
        index_batch: int = INDEX_BATCH,
        workers: int = UPLOAD_WORKERS,
    ) -> None:
        if not sessions.is_dir():
            raise FileNotFoundError(f"{sessions}: no such sessions folder")
        self.client = client
        self.location = location
        self.sessions = sessions
        self.policies = policies
        self.delete = delete
        self.progress = progress or (lambda _text: None)
        self.index_batch = max(1, index_batch)
        self.workers = max(1, workers)
        self._stale: dict[str, list[str]] = {}
        self._existing: set[str] = set()
        self._transfer_lock = threading.Lock()
        self._transfer_manager: Any = None
        self.origin = f"{socket.gethostname()}:{sessions.resolve()}"
        self.cache = HashCache(sessions)
        self.report = SyncReport(location.url())
        self._pending: list[FleetEntry] = []

    def run(self) -> SyncReport:
        start = time.perf_counter()
        try:
            self.client.head_bucket(Bucket=self.location.bucket)
        except Exception as exc:
            raise ObjectStoreError(error_text(exc, f"cannot reach bucket {self.location.bucket!r}")) from exc
        entries, _ = load_index(self.client, self.location)
        self.report.index_entries = len(entries)
        by_key = {e.key: e for e in entries}
        by_origin_name = {(e.origin, Path(e.key).name): e for e in entries}
        files = sorted(p for p in self.sessions.glob("*.mcap") if p.is_file())
        self._stale = self._stale_uploads()
        self._existing = self._listed_keys()
        with ThreadPoolExecutor(self.workers, thread_name_prefix="followme-sync") as pool:
            futures = [pool.submit(self._session, path, by_key, by_origin_name) for path in files]
            for future in as_completed(futures):
                entry = future.result()
                if entry is not None:
                    self._pending.append(entry)
                if len(self._pending) >= self.index_batch:
                    self._flush()
        self._flush()
        if self.policies is not None and self.policies.is_dir():
            self._policies(self.policies)
        if self.delete:
            self._delete(entries, {p.name for p in files})
        self.cache.save()
        self.report.seconds = time.perf_counter() - start
        return self.report

    # -- sessions --------------------------------------------------------------------------------------

    def _session(
        self, path: Path, by_key: dict[str, FleetEntry], by_origin_name: dict[tuple[str, str], FleetEntry]
    ) -> FleetEntry | None:
        """Sync one session (on a worker thread); its index entry when the index must change."""
        recent = time.time() - path.stat().st_mtime < BEING_WRITTEN_S
        if being_recorded(path) or (recent and not _closed(path)):
            self.report.recording.append(str(path))
            return None
        local_sha = self.cache.sha256(path)
        known = by_origin_name.get((self.origin, path.name))
        labels = labels_path(path)
        labels_sha = self.cache.sha256(labels) if labels.is_file() else ""
        if known is not None and self.cache.sent(self.location.url(), known.key) == local_sha:
            if labels_sha != known.labels_sha256:
                return self._labels(known, path, labels_sha)
            self.report.unchanged += 1
            return None
        entry = list_entry(path)
        if entry.status == "truncated":
            with tempfile.TemporaryDirectory(prefix="followme-sync-") as tmp:
                from recorder.recover import recover

                copy = Path(tmp) / path.name
                recover(path, copy)
                recovered = list_entry(copy)
                synced = self._upload_session(path, copy, recovered, local_sha, by_key, recovered=True)
            self.report.recovered.append(str(path))
        elif entry.ok:
            synced = self._upload_session(path, path, entry, local_sha, by_key, recovered=False)
        else:
            self.report.skipped.append({"session": str(path), "reason": entry.reason or entry.status})
            return None
        return self._labels(synced, path, labels_sha)

    def _upload_session(
        self,
        source: Path,
        upload: Path,
        entry: LibraryEntry,
        local_sha: str,
        by_key: dict[str, FleetEntry],
        *,
        recovered: bool,
    ) -> FleetEntry:
        sha = local_sha if upload == source else file_sha256(upload)
        chair = entry.chair_id or "unknown"
        key = self.location.key("sessions", chair, source.name)
        other = by_key.get(key)
        if other is not None and other.origin != self.origin and other.sha256 != sha:
            key = self.location.key("sessions", chair, f"{source.stem}-{sha[:8]}{source.suffix}")
        if key in self._existing and self._object_sha(key) == sha:
            self.report.indexed_only.append(str(source))
        else:
            tags = {"followme-chair": chair, "followme-recovered": str(recovered).lower()}
            self._put_file(upload, key, sha, tags)
            self.report.uploaded.append(str(source))
        self.cache.mark_sent(self.location.url(), key, local_sha)
        self.progress(f"sent {source.name}")
        return FleetEntry(
            key=key,
            chair_id=chair,
            name=entry.name,
            sha256=sha,
            size=upload.stat().st_size,
            start=entry.start,
            duration_s=entry.duration_s,
            ticks=entry.ticks,
            modes=entry.modes,
            intervention_ticks=entry.intervention_ticks or 0,
            events=entry.events,
            labels=entry.labels,
            recovered=recovered,
            source=entry.source,
            policy=entry.policy,
            origin=self.origin,
            synced_at=utc_now_iso(),
        )

    def _labels(self, entry: FleetEntry, session: Path, labels_sha: str) -> FleetEntry:
        """``entry`` with the session's labels sidecar sent (when it has one: ``labels_sha``)."""
        if not labels_sha:
            return entry
        labels = labels_path(session)
        key = entry.key.removesuffix(".mcap") + ".labels.json"
        self._put_file(labels, key, labels_sha, {})
        self.report.labels.append(str(labels))
        counts: dict[str, int] = {}
        try:
            for segment in load_labels(session).segments:
                counts[segment.kind] = counts.get(segment.kind, 0) + 1
        except LabelsError:
            counts = entry.labels  # a damaged file is still synced as it is: training refuses it
        return replace(entry, labels_key=key, labels_sha256=labels_sha, labels=counts)

    def _flush(self) -> None:
        if self._pending:
            self.report.index_entries = len(update_index(self.client, self.location, self._pending))
            self.cache.save()
            self.progress(f"indexed {len(self._pending)} sessions")
            self._pending = []

    # -- policies and deletion -------------------------------------------------------------------------

    def _policies(self, folder: Path) -> None:
        chair = _chair_of_folder(self.sessions)
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            if path.name.endswith((".tmp", ".partial")):
                continue  # a checkpoint or registry being written
            key = self.location.key("policies", chair, path.relative_to(folder).as_posix())
            sha = self.cache.sha256(path)
            if self.cache.sent(self.location.url(), key) == sha:
                continue
            self._put_file(path, key, sha, {})
            self.cache.mark_sent(self.location.url(), key, sha)
            self.report.policies += 1

    def _delete(self, entries: list[FleetEntry], local_names: set[str]) -> None:
        gone = [e for e in entries if e.origin == self.origin and Path(e.key).name not in local_names]
        for entry in gone:
            for key in filter(None, (entry.key, entry.labels_key)):
                self.client.delete_object(Bucket=self.location.bucket, Key=key)
            self.report.deleted.append(entry.key)
        if gone:
            written = update_index(self.client, self.location, remove=[e.key for e in gone])
            self.report.index_entries = len(written)

    # -- objects ---------------------------------------------------------------------------------------

    def _object_sha(self, key: str) -> str:
        try:
            head = self.client.head_object(Bucket=self.location.bucket, Key=key)
        except Exception as exc:
            if error_code(exc) in ("404", "NoSuchKey", "NotFound"):
                return ""
            raise ObjectStoreError(error_text(exc, f"cannot read {self.location.url(key)}")) from exc
        return str(head.get("Metadata", {}).get("sha256", ""))

    def _listed_keys(self) -> set[str]:
        """The session objects already under the prefix (one listing: no ``HEAD`` for new keys)."""
        keys: set[str] = set()
        pages = self.client.get_paginator("list_objects_v2").paginate(
            Bucket=self.location.bucket, Prefix=self.location.key("sessions") + "/"
        )
        for page in pages:
            keys.update(item["Key"] for item in page.get("Contents", []))
        return keys

    def _transfer(self) -> Any:
        """One transfer manager for the whole sync (its threads shared by every upload)."""
        with self._transfer_lock:
            if self._transfer_manager is None:
                self._transfer_manager = shared_transfer(self.client, self.workers)
            return self._transfer_manager

    def _stale_uploads(self) -> dict[str, list[str]]:
        """Multipart uploads left unfinished under the prefix (a killed sync's), by key."""
        stale: dict[str, list[str]] = {}
        pages = self.client.get_paginator("list_multipart_uploads").paginate(
            Bucket=self.location.bucket, Prefix=self.location.key()
        )
        for page in pages:
            for upload in page.get("Uploads", []):
                stale.setdefault(upload["Key"], []).append(upload["UploadId"])
        return stale

    def _put_file(self, path: Path, key: str, sha: str, metadata: dict[str, str]) -> None:
        bucket = self.location.bucket
        try:
            for upload_id in self._stale.pop(key, []):  # never visible, but they cost storage
                self.client.abort_multipart_upload(Bucket=bucket, Key=key, UploadId=upload_id)
            self._transfer().upload_file(
                str(path), bucket, key, extra_args={"Metadata": {"sha256": sha, **metadata}}
            )
        except ObjectStoreError:
            raise
        except Exception as exc:
            where = f"cannot upload {path} to {self.location.url(key)}"
            raise ObjectStoreError(error_text(exc, where)) from exc
        self.report.bytes_sent += path.stat().st_size


def shared_transfer(client: Any, concurrency: int) -> Any:
    """boto3's ``S3Transfer`` with room for ``concurrency`` uploads at once (multipart past 16 MB)."""
    from boto3.s3.transfer import S3Transfer, TransferConfig

    config = TransferConfig(multipart_threshold=16 * 1024 * 1024, max_concurrency=concurrency)
    return S3Transfer(client, config)


def _closed(path: Path) -> bool:
    """The file ends with an MCAP footer (its recorder closed it)."""
    from recorder.mcapio import has_footer

    with path.open("rb") as stream:
        return has_footer(stream)


def _chair_of_folder(sessions: Path) -> str:
    """The chair whose policies these are: the chair of the folder's newest session, else ``unknown``."""
    newest = sorted(sessions.glob("*.mcap"), key=lambda p: p.stat().st_mtime, reverse=True)
    for path in newest:
        entry = list_entry(path)
        if entry.chair_id:
            return entry.chair_id
    return "unknown"


__all__ = [
    "STATE_NAME",
    "UPLOAD_WORKERS",
    "FleetSync",
    "HashCache",
    "SyncReport",
    "shared_transfer",
]
