"""The access token in front of the Foxglove server, off the loopback interface.

Foxglove's WebSocket protocol has no authentication, and ``foxglove-sdk``'s server admits every
client. The followme UI admits a browser off the loopback interface only with its access token, and
a Foxglove viewer on the same network must not be the way around that: it sees where the leader
walks and everything the chair records. So off loopback the SDK's server binds ``127.0.0.1`` on a
free port, and this relay listens on the address the user asked for. It reads each connection's
HTTP upgrade request, admits it only when its query carries the token (``ws://HOST:PORT/?token=…``:
Foxglove's "Open connection" takes that address as it is), and then copies bytes both ways,
unchanged: the protocol spoken is the SDK's, the relay never parses a frame.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import logging
import threading
from urllib.parse import parse_qs, urlsplit

log = logging.getLogger(__name__)

HEAD_LIMIT = 16 * 1024
"""An upgrade request longer than this is refused (a real one is well under 1 kB)."""
HEAD_TIMEOUT_S = 5.0
CHUNK = 64 * 1024


def _forbidden(text: str) -> bytes:
    body = text.encode() + b"\n"
    return (
        b"HTTP/1.1 403 Forbidden\r\nContent-Type: text/plain; charset=utf-8\r\n"
        + f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode()
        + body
    )


def token_of(request_head: bytes) -> str:
    """The ``token`` query parameter of an HTTP request's first line ('' when there is none)."""
    line = request_head.split(b"\r\n", 1)[0].decode("latin-1")
    parts = line.split(" ")
    if len(parts) < 2:
        return ""
    return parse_qs(urlsplit(parts[1]).query).get("token", [""])[0]


class TokenRelay:
    """Listens on ``host:port``; relays connections that carry ``token`` to ``127.0.0.1:upstream``."""

    def __init__(self, host: str, port: int, upstream_port: int, token: str) -> None:
        if not token:
            raise ValueError("a token relay needs a token")
        self.host = host
        self.port = port
        self.upstream_port = upstream_port
        self.token = token
        self.refused = 0
        """Connections turned away (no token, a wrong one, or no request)."""
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: asyncio.base_events.Server | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Bind and serve in a thread of its own (``OSError`` if the address is taken)."""
        self._thread = threading.Thread(target=self._run, name="followme-foxglove-relay", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        loop = self._loop
        if loop is not None and loop.is_running():
            loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            self._server = loop.run_until_complete(asyncio.start_server(self._admit, self.host, self.port))
            self.port = self._server.sockets[0].getsockname()[1]
        except BaseException as exc:
            self._error = exc
            self._ready.set()
            loop.close()
            return
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            self._server.close()
            for task in asyncio.all_tasks(loop):
                task.cancel()
            with contextlib.suppress(Exception):
                loop.run_until_complete(asyncio.sleep(0))
            loop.close()

    async def _admit(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
        except (asyncio.TimeoutError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, OSError):
            self.refused += 1
            writer.close()
            return
        if len(head) > HEAD_LIMIT or not hmac.compare_digest(token_of(head), self.token):
            self.refused += 1
            writer.write(
                _forbidden(
                    "This followme Foxglove server needs its access token: connect to "
                    "ws://HOST:PORT/?token=... as followme printed it."
                )
            )
            with contextlib.suppress(OSError):
                await writer.drain()
            writer.close()
            return
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.upstream_port)
        except OSError as exc:
            log.warning("Foxglove relay: the server on 127.0.0.1:%d refused: %s", self.upstream_port, exc)
            writer.close()
            return
        up_writer.write(head)
        await asyncio.gather(_pipe(reader, up_writer), _pipe(up_reader, writer))


async def _pipe(source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
    try:
        while data := await source.read(CHUNK):
            sink.write(data)
            await sink.drain()
    except (OSError, asyncio.IncompleteReadError):
        pass
    finally:
        with contextlib.suppress(OSError):
            sink.close()


__all__ = ["TokenRelay", "token_of"]
