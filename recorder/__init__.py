"""The session format: how followme records, reads and salvages its follow-me sessions.

One session is one MCAP file in the ROS 2 profile (``docs/session-format.md`` describes every topic
and field). The layers, lowest first; nothing imports a layer above it:

``model``      the tick data model (no I/O)
``schemas``    message types and CDR serialization (rosbags)
``metadata``   the session's metadata records
``mcapio``     crash-tolerant sequential scanning of MCAP files
``decode``     bulk CDR → numpy decoding, checked against rosbags
``writer``     ``SessionWriter``: non-blocking recording from the 50 Hz loop
``arrays``     ``SessionArrays``: a session as per-tick columns
``columns``    per-topic column buffers and their alignment onto tick rows
``reader``     ``read_summary``, ``read_session``, ``read_attachment``
``recover``    salvage a truncated session into a fresh file
``info``       ``session_info`` for ``followme info``
``synthetic``  reproducible synthetic ticks for tests and benchmarks
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from recorder.arrays import SessionArrays
    from recorder.errors import (
        CorruptSessionError,
        NotASessionError,
        NotMcapError,
        SessionError,
        TruncatedSessionError,
        WriterError,
    )
    from recorder.info import session_info
    from recorder.metadata import FORMAT_VERSION, SessionMetadata
    from recorder.reader import (
        AttachmentInfo,
        SessionSummary,
        TopicInfo,
        read_attachment,
        read_session,
        read_summary,
    )
    from recorder.recover import RecoverReport
    from recorder.writer import SessionWriter, WriterStats

# The names below are imported on first use (PEP 562), so ``import recorder.model`` (which the loop
# and the CLI do at start-up) does not pay for numpy, mcap and rosbags (~0.3 s). The function
# ``recover`` is not among them: its name is taken by the module, so use
# ``from recorder.recover import recover``.
_EXPORTS = {
    "SessionArrays": "recorder.arrays",
    "CorruptSessionError": "recorder.errors",
    "NotASessionError": "recorder.errors",
    "NotMcapError": "recorder.errors",
    "SessionError": "recorder.errors",
    "TruncatedSessionError": "recorder.errors",
    "WriterError": "recorder.errors",
    "session_info": "recorder.info",
    "FORMAT_VERSION": "recorder.metadata",
    "SessionMetadata": "recorder.metadata",
    "AttachmentInfo": "recorder.reader",
    "SessionSummary": "recorder.reader",
    "TopicInfo": "recorder.reader",
    "read_attachment": "recorder.reader",
    "read_session": "recorder.reader",
    "read_summary": "recorder.reader",
    "RecoverReport": "recorder.recover",
    "SessionWriter": "recorder.writer",
    "WriterStats": "recorder.writer",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'recorder' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


__all__ = [
    "FORMAT_VERSION",
    "AttachmentInfo",
    "CorruptSessionError",
    "NotASessionError",
    "NotMcapError",
    "RecoverReport",
    "SessionArrays",
    "SessionError",
    "SessionMetadata",
    "SessionSummary",
    "SessionWriter",
    "TopicInfo",
    "TruncatedSessionError",
    "WriterError",
    "WriterStats",
    "read_attachment",
    "read_session",
    "read_summary",
    "session_info",
]
