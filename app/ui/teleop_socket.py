"""The teleop page and its socket (``/teleop/ws``), as the live UI's part of the gateway's site.

The socket carries JSON messages between a browser operator and the :class:`~app.core.teleop.TeleopHub`
(see ``docs/ui.md``; every message is defined once, in :mod:`app.ui.page_messages`): commands with
sequence numbers and the deadman, taking and releasing control, the e-stop and pings from the page; a
welcome, acknowledgements and, 20 times a second, what the chair applied and who drives, to the page.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from typing import Any
from urllib.parse import parse_qs, urlsplit

import websockets
from websockets.asyncio.server import ServerConnection

from app.core.teleop import TeleopHub
from app.ui import page_messages as pm
from app.ui.gateway import CSS, HTML, JAVASCRIPT, Site

TELEOP_SOCKET = "/teleop/ws"
TELEOP_FRAME_PATH = "/teleop-frame"
STATE_PERIOD_S = 0.05
"""How often a teleop page is told what the chair applied (20 Hz)."""
TELEOP_PAGES = {
    "/teleop.html": ("teleop.html", HTML),
    "/teleop": ("teleop.html", HTML),
    "/teleop.js": ("teleop.js", JAVASCRIPT),
    "/teleop-worker.js": ("teleop-worker.js", JAVASCRIPT),
    "/teleop.css": ("teleop.css", CSS),
}
TELEOP_PUBLIC = frozenset({"/teleop.js", "/teleop.css", "/teleop-worker.js"})


class TeleopSocket:
    """One hub's socket handler; ``state()`` is what every page is told 20 times a second."""

    def __init__(self, hub: TeleopHub, state: Callable[[], dict[str, Any]]) -> None:
        self.hub = hub
        self._state = state

    def site(self) -> Site:
        return Site(
            pages=TELEOP_PAGES,
            public=TELEOP_PUBLIC,
            frames={TELEOP_FRAME_PATH: ("/teleop.html", "?embed=1&name=ui%20panel")},
            sockets={TELEOP_SOCKET: self.handle},
        )

    async def handle(self, connection: ServerConnection) -> None:
        request = connection.request
        query = parse_qs(urlsplit(request.path).query) if request else {}
        name = query.get("name", ["browser"])[0]
        address = str(connection.remote_address[0]) if connection.remote_address else ""
        hub = self.hub
        client = hub.connect(name, address)
        await connection.send(
            pm.to_page(
                pm.Welcome(client.client_id, client.name, {"v": hub.v_limit, "omega": hub.omega_limit})
            )
        )
        pusher = asyncio.create_task(self._push_state(connection, client.client_id))
        try:
            async for message in connection:
                reply = self.on_message(client.client_id, message)
                if reply is not None:
                    await connection.send(pm.to_page(reply))
        except websockets.exceptions.ConnectionClosed:
            pass
        finally:
            hub.disconnect(client.client_id)
            pusher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pusher

    def on_message(self, client_id: int, message: str | bytes) -> Any | None:
        """Apply one page message; the reply to send back (a ``page_messages`` dataclass), if any."""
        try:
            parsed = pm.from_page(message)
        except pm.PageMessageError as exc:
            return pm.Error(str(exc))
        hub = self.hub
        if isinstance(parsed, pm.Cmd):
            result = hub.command(client_id, parsed.seq, parsed.v, parsed.omega, parsed.deadman)
            return pm.Ack(parsed.seq, parsed.t, result.accepted, result.reason)
        if isinstance(parsed, pm.TakeControl):
            hub.take_control(client_id)
        elif isinstance(parsed, pm.ReleaseControl):
            hub.release_control(client_id)
        elif isinstance(parsed, pm.Estop):
            hub.estop(client_id)
        elif isinstance(parsed, pm.Ping):
            return pm.Pong(parsed.t)
        return None

    async def _push_state(self, connection: ServerConnection, client_id: int) -> None:
        with contextlib.suppress(websockets.exceptions.ConnectionClosed):
            while True:
                driver = self.hub.driver
                state = pm.State(
                    **self._state(),
                    driver=driver.name if driver else None,
                    you_drive=driver is not None and driver.client_id == client_id,
                    clients=len(self.hub.clients),
                )
                await connection.send(pm.to_page(state))
                await asyncio.sleep(STATE_PERIOD_S)


__all__ = ["STATE_PERIOD_S", "TELEOP_FRAME_PATH", "TELEOP_SOCKET", "TeleopSocket"]
