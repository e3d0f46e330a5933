"""The recorder's exceptions: one base class, one subclass per way a session file can be wrong.

Every error names the file and the cause, because the person who sees it is usually in the field with a
laptop and a folder of recordings, not in a debugger. Callers that only want "this file is unusable"
catch :class:`SessionError`; the CLI picks the subclass to decide what to suggest (a truncated file can
be salvaged with ``followme recover``, a file that is not MCAP cannot).
"""

from __future__ import annotations

import os


class SessionError(Exception):
    """A session file could not be written or read. ``path`` is the file, ``cause`` the reason."""

    def __init__(self, path: str | os.PathLike[str], cause: str) -> None:
        self.path = os.fspath(path)
        self.cause = cause
        super().__init__(f"{self.path}: {cause}")


class NotMcapError(SessionError):
    """The file does not start with the MCAP magic bytes (or is empty): it is not an MCAP file at all."""


class TruncatedSessionError(SessionError):
    """The file is MCAP but ends early: no footer or summary, or cut in the middle of a record.

    This is what a recorder killed mid-session (SIGKILL, power loss) leaves behind. Everything up to the
    last complete chunk is still there; ``followme recover IN OUT`` writes it to a fresh, indexed file.
    """

    def __init__(self, path: str | os.PathLike[str], cause: str) -> None:
        p = os.fspath(path)
        super().__init__(p, f"{cause}; run `followme recover {p} OUT.mcap` to salvage the complete part")


class CorruptSessionError(SessionError):
    """The file's records are framed correctly but their content is damaged (bad chunk CRC, bad data).

    Unlike truncation this is not what a crash leaves; it points to storage trouble. ``followme recover``
    skips the damaged chunks and keeps the rest.
    """

    def __init__(self, path: str | os.PathLike[str], cause: str) -> None:
        p = os.fspath(path)
        super().__init__(p, f"{cause}; `followme recover {p} OUT.mcap` keeps everything around the damage")


class NotASessionError(SessionError):
    """A valid MCAP file that is not a followme session (no ``followme.session`` metadata or no ticks)."""


class WriterError(SessionError):
    """Writing a session failed (on the writer thread or when opening the file)."""


__all__ = [
    "CorruptSessionError",
    "NotASessionError",
    "NotMcapError",
    "SessionError",
    "TruncatedSessionError",
    "WriterError",
]
