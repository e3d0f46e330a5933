"""Session metadata: the MCAP metadata records a session carries besides its messages.

MCAP metadata records are named string→string maps, stored outside the chunks and indexed in the
summary, so ``followme info`` can show them without decoding a single message. A session has:

``followme.session`` (written first, right after the header)
    How the session was made: :data:`FORMAT_VERSION`, the software version, the scenario, the seed,
    the controller, the radio mounts and sensor model (JSON text), operator notes, ... Any extra
    string keys are kept.
``followme.notes`` (zero or more, written whenever :meth:`SessionWriter.set_notes` is called)
    ``{"operator_notes": text}``; the last one wins, so notes typed at the end of a session replace
    those given at the start without rewriting the first record.
``followme.stats`` (written at close)
    Tick counts per mode and the intervention count, so a summary can report the mode shares without
    decoding ``/followme/tick``. A crashed session lacks it; readers then count from the ticks.
``followme.recovery`` (only in files written by ``recover``)
    Where the data came from and how much was lost.

Values are strings because MCAP metadata is string→string; structured values are JSON text.
"""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Mapping
from dataclasses import dataclass, field

import followme

FORMAT_VERSION = "1"
"""Version of the session layout described in docs/session-format.md. Bump on incompatible changes."""

SESSION_RECORD = "followme.session"
NOTES_RECORD = "followme.notes"
STATS_RECORD = "followme.stats"
RECOVERY_RECORD = "followme.recovery"

FORMAT_VERSION_KEY = "format_version"
SOFTWARE_VERSION_KEY = "software_version"
CREATED_KEY = "created"
NOTES_KEY = "operator_notes"


def utc_now_iso() -> str:
    """The current time as ISO 8601 in UTC, to the second (``2026-05-01T12:00:00+00:00``)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def ns_to_iso(stamp_ns: int) -> str:
    """Nanoseconds since the Unix epoch as an ISO 8601 UTC string (microsecond precision)."""
    seconds, rest = divmod(int(stamp_ns), 1_000_000_000)
    moment = _dt.datetime.fromtimestamp(seconds, _dt.timezone.utc) + _dt.timedelta(microseconds=rest // 1000)
    return moment.isoformat(timespec="microseconds")


def _json_text(value: object) -> str:
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


SIM_CHAIR_ID = "sim"
"""The ``chair_id`` of sessions recorded from the simulated chair."""


@dataclass(frozen=True)
class SessionMetadata:
    """The well-known keys of ``followme.session`` as typed fields; ``extra`` holds any other keys.

    ``radio_mounts`` and ``sensor_model`` are stored as JSON text: pass the text, or any JSON-able
    object and it is dumped for you. Empty fields are left out of the record.
    """

    session_name: str = ""
    chair_id: str = ""
    """Which chair recorded it (the hardware file's ``chair_id``, ``--chair-id``, or ``sim``)."""
    scenario: str = ""
    seed: int | None = None
    controller: str = ""
    radio_mounts: object = None
    sensor_model: object = None
    operator_notes: str = ""
    created: str = ""
    extra: Mapping[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, str]:
        out: dict[str, str] = dict(self.extra)
        for key in ("session_name", "chair_id", "scenario", "controller", "operator_notes", "created"):
            value = getattr(self, key)
            if value:
                out[key] = value
        if self.seed is not None:
            out["seed"] = str(self.seed)
        for key in ("radio_mounts", "sensor_model"):
            value = getattr(self, key)
            if value is not None:
                out[key] = _json_text(value)
        return out


def session_record(metadata: Mapping[str, str] | SessionMetadata) -> dict[str, str]:
    """The ``followme.session`` record for ``metadata``: checked, with the required keys filled in.

    Raises ``TypeError`` when a key or value is not a string (MCAP metadata cannot hold it) and
    ``ValueError`` when the caller sets a ``format_version`` other than this library's.
    """
    data = metadata.to_dict() if isinstance(metadata, SessionMetadata) else dict(metadata)
    for key, value in data.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise TypeError(
                f"session metadata must map str to str; got {key!r}: {value!r} ({type(value).__name__})"
            )
    given = data.get(FORMAT_VERSION_KEY, FORMAT_VERSION)
    if given != FORMAT_VERSION:
        raise ValueError(f"format_version {given!r} given, but this recorder writes {FORMAT_VERSION!r}")
    data[FORMAT_VERSION_KEY] = FORMAT_VERSION
    data.setdefault(SOFTWARE_VERSION_KEY, followme.__version__)
    data.setdefault(CREATED_KEY, utc_now_iso())
    return data


def check_record(name: str, data: Mapping[str, str]) -> dict[str, str]:
    """Validate a free-form metadata record (name non-empty, str→str) and return a plain copy."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a metadata record needs a non-empty name, got {name!r}")
    out = dict(data)
    for key, value in out.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise TypeError(f"metadata record {name!r} must map str to str; got {key!r}: {value!r}")
    return out


def merged_metadata(records: list[tuple[str, dict[str, str]]]) -> dict[str, str]:
    """The session's metadata as one dict: ``followme.session`` with the latest notes applied."""
    out: dict[str, str] = {}
    for name, data in records:
        if name == SESSION_RECORD:
            out.update(data)
    for name, data in records:
        if name == NOTES_RECORD and NOTES_KEY in data:
            out[NOTES_KEY] = data[NOTES_KEY]
    return out


def radio_mounts(metadata: Mapping[str, str]) -> tuple[tuple[float, float, float], ...] | None:
    """The ``radio_mounts`` key as ``((x, y, yaw), ...)`` in the chair frame, or ``None``.

    ``None`` when the key is missing or is not a JSON list of objects with numeric ``x`` and ``y``
    (``yaw`` defaults to 0): a recording that does not say where its radios sit.
    """
    text = metadata.get("radio_mounts")
    if not text:
        return None
    try:
        mounts = json.loads(text)
        return tuple((float(m["x"]), float(m["y"]), float(m.get("yaw", 0.0))) for m in mounts)
    except (ValueError, TypeError, KeyError, AttributeError):
        return None


def sensor_field_of_view(metadata: Mapping[str, str]) -> float | None:
    """The radios' angle-of-arrival half field of view (rad) from ``sensor_model``, or ``None``."""
    text = metadata.get("sensor_model")
    if not text:
        return None
    try:
        value = float(json.loads(text)["fov_rad"])
    except (ValueError, TypeError, KeyError):
        return None
    return value if 0.0 < value <= 3.2 else None


__all__ = [
    "FORMAT_VERSION",
    "NOTES_RECORD",
    "RECOVERY_RECORD",
    "SESSION_RECORD",
    "SIM_CHAIR_ID",
    "STATS_RECORD",
    "SessionMetadata",
    "check_record",
    "merged_metadata",
    "ns_to_iso",
    "radio_mounts",
    "sensor_field_of_view",
    "session_record",
    "utc_now_iso",
]
