"""The fleet index: one object, ``PREFIX/index.jsonl``, a line per synced session.

Every command that lists a fleet reads this one object instead of listing and opening thousands of
sessions: ``followme review s3://…`` shows the library from it, and ``--chair``, ``--since`` and
``--min-interventions`` select from it.

**Updated atomically, so chairs syncing at once never lose each other's entries.** An update reads
the index and its ETag, merges its own entries into what it read, and writes it back with
``If-Match: <ETag>`` (``If-None-Match: *`` when there is none yet). A chair that wrote in between
changed the ETag, so the write fails with ``412 Precondition Failed`` and the update starts over from
the new index (with a random back-off): optimistic concurrency on the store's own conditional writes,
no lock service. S3, MinIO, Ceph and moto implement them.
"""

from __future__ import annotations

import json
import random
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from app.fleet.objectstore import ObjectStoreError, S3Location, error_code, error_text

INDEX_NAME = "index.jsonl"
INDEX_FORMAT = "followme.fleet-index"
UPDATE_ATTEMPTS = 30


@dataclass(frozen=True)
class FleetEntry:
    """One synced session: where it is, what it holds, and the hashes that say whether it changed."""

    key: str
    """The session's object key."""
    chair_id: str
    name: str
    sha256: str
    """Of the object as uploaded (the recovered copy, for a truncated session)."""
    size: int
    start: str | None = None
    """ISO 8601 (UTC) of the first tick."""
    duration_s: float = 0.0
    ticks: int = 0
    modes: dict[str, float] = field(default_factory=dict)
    """Share of ticks per mode."""
    intervention_ticks: int = 0
    events: dict[str, int] = field(default_factory=dict)
    labels: dict[str, int] = field(default_factory=dict)
    """Review labels by kind."""
    labels_key: str = ""
    labels_sha256: str = ""
    recovered: bool = False
    """Uploaded as the recovered copy of a truncated file (the local file is left as it was)."""
    source: str = ""
    policy: str = ""
    origin: str = ""
    """``host:path`` of the sessions folder it was synced from (what ``--delete`` may remove)."""
    synced_at: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FleetEntry:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


@dataclass(frozen=True)
class IndexFilter:
    """What ``--chair``, ``--since`` and ``--min-interventions`` select."""

    chairs: tuple[str, ...] = ()
    since: str = ""
    """ISO 8601 date or time: sessions that start at or after it."""
    min_interventions: int = 0

    def __call__(self, entry: FleetEntry) -> bool:
        if self.chairs and entry.chair_id not in self.chairs:
            return False
        if self.since and (entry.start or "") < self.since:
            return False
        return entry.intervention_ticks >= self.min_interventions


def index_key(location: S3Location) -> str:
    return location.key(INDEX_NAME)


def parse_index(body: bytes, where: str = "the fleet index") -> list[FleetEntry]:
    """The entries of an index object (``ObjectStoreError`` naming the line that is not one)."""
    entries = []
    for number, line in enumerate(body.decode("utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            data = json.loads(line)
            if number == 1 and data.get("format") == INDEX_FORMAT:
                continue
            entries.append(FleetEntry.from_dict(data))
        except (ValueError, TypeError, AttributeError) as exc:
            raise ObjectStoreError(f"{where}, line {number}: not an index entry ({exc})") from None
    return entries


def dump_index(entries: Iterable[FleetEntry]) -> bytes:
    head = json.dumps({"format": INDEX_FORMAT, "version": 1})
    lines = [head, *(json.dumps(e.as_dict(), sort_keys=True) for e in sorted(entries, key=lambda e: e.key))]
    return ("\n".join(lines) + "\n").encode("utf-8")


def load_index(client: Any, location: S3Location) -> tuple[list[FleetEntry], str | None]:
    """The index and its ETag (``[], None`` when there is none yet)."""
    key = index_key(location)
    try:
        response = client.get_object(Bucket=location.bucket, Key=key)
    except Exception as exc:
        if error_code(exc) in ("NoSuchKey", "404"):
            return [], None
        raise ObjectStoreError(error_text(exc, f"cannot read {location.url(key)}")) from exc
    return parse_index(response["Body"].read(), location.url(key)), str(response["ETag"])


def update_index(
    client: Any,
    location: S3Location,
    upsert: Iterable[FleetEntry] = (),
    remove: Iterable[str] = (),
) -> list[FleetEntry]:
    """Merge ``upsert`` (by key) into the index and drop the keys in ``remove``, atomically.

    Returns the index as written. Retries on a concurrent writer's change (see the module's text).
    """
    upserts = list(upsert)
    removals = set(remove)
    key = index_key(location)
    for attempt in range(UPDATE_ATTEMPTS):
        entries, etag = load_index(client, location)
        merged = {e.key: e for e in entries if e.key not in removals}
        merged.update({e.key: e for e in upserts})
        condition = {"IfMatch": etag} if etag is not None else {"IfNoneMatch": "*"}
        try:
            client.put_object(
                Bucket=location.bucket,
                Key=key,
                Body=dump_index(merged.values()),
                ContentType="application/x-ndjson",
                **condition,
            )
        except Exception as exc:
            if error_code(exc) in ("PreconditionFailed", "ConditionalRequestConflict", "412", "409"):
                time.sleep(random.uniform(0.01, 0.05) * (attempt + 1))
                continue
            raise ObjectStoreError(error_text(exc, f"cannot write {location.url(key)}")) from exc
        return sorted(merged.values(), key=lambda e: e.key)
    raise ObjectStoreError(
        f"{location.url(key)}: still changing after {UPDATE_ATTEMPTS} attempts; sync again"
    )


__all__ = [
    "INDEX_NAME",
    "FleetEntry",
    "IndexFilter",
    "dump_index",
    "index_key",
    "load_index",
    "parse_index",
    "update_index",
]
