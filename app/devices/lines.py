"""Text output read as lines: the shared front end of the Qorvo and Decawave parsers.

Bytes arrive in any pieces; :class:`LineBuffer` returns complete lines (``\\n``-terminated, a trailing
``\\r`` stripped, decoded as ASCII with anything else replaced, so binary noise cannot raise). A
"line" longer than ``max_line`` without a newline is noise or a stuck stream: it is dropped and
counted, so memory stays bounded whatever the port sends.
"""

from __future__ import annotations

from app.devices.measurement import ParserStats


class LineBuffer:
    def __init__(self, stats: ParserStats, max_line: int = 4096) -> None:
        self.stats = stats
        self.max_line = max_line
        self._pending = bytearray()

    @property
    def buffered(self) -> int:
        return len(self._pending)

    def feed(self, data: bytes) -> list[str]:
        self._pending += data
        *complete, rest = self._pending.split(b"\n")
        self._pending = bytearray(rest)
        if len(self._pending) > self.max_line:
            self.stats.reject("line_too_long")
            self.stats.garbage_bytes += len(self._pending)
            self._pending.clear()
        lines = []
        for raw in complete:
            if len(raw) > self.max_line:
                self.stats.reject("line_too_long")
                self.stats.garbage_bytes += len(raw) + 1
                continue
            lines.append(raw.rstrip(b"\r").decode("ascii", errors="replace"))
        return lines


__all__ = ["LineBuffer"]
