"""The teleop page and its socket (``/teleop/ws``), as the live UI's part of the gateway's site.

The socket carries JSON messages between a browser operator and the :class:`~app.core.teleop.TeleopHub`
(see ``docs/ui.md``): commands with sequence numbers and the deadman, taking and releasing control,
the e-stop and pings from the page; a welcome, acknowledgements and, 20 times a second, what the
chair applied and who drives, to the page.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Callable
from typing import Any
from urllib.parse import parse_qs, urlsplit

import websockets
from websockets.asyncio.server import ServerConnection

from app.core.teleop import TeleopHub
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
            json.dumps(
                {
                    "type": "welcome",
                    "id": client.client_id,
                    "name": client.name,
                    "limits": {"v": hub.v_limit, "omega": hub.omega_limit},
                }
            )
        )
        pusher = asyncio.create_task(self._push_state(connection, client.client_id))
        try:
            async for message in connection:
                reply = self.on_message(client.client_id, message)
                if reply is not None:
                    await connection.send(json.dumps(reply))
        except websockets.exceptions.ConnectionClosed:
            pass
        finally:
            hub.disconnect(client.client_id)
            pusher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pusher

    def on_message(self, client_id: int, message: str | bytes) -> dict[str, Any] | None:
        try:
            data = json.loads(message)
            kind = data["type"]
        except (ValueError, KeyError, TypeError):
            return {"type": "error", "message": "expected a JSON object with a 'type'"}
        hub = self.hub
        if kind == "cmd":
            try:
                seq = int(data["seq"])
                v = float(data.get("v", 0.0))
                omega = float(data.get("omega", 0.0))
                deadman = bool(data.get("deadman", False))
            except (KeyError, TypeError, ValueError):
                return {"type": "error", "message": "cmd needs seq, v, omega, deadman"}
            result = hub.command(client_id, seq, v, omega, deadman)
            return {
                "type": "ack",
                "seq": seq,
                "t": data.get("t"),
                "accepted": result.accepted,
                "reason": result.reason,
            }
        if kind == "take_control":
            hub.take_control(client_id)
        elif kind == "release_control":
            hub.release_control(client_id)
        elif kind == "estop":
            hub.estop(client_id)
        elif kind == "ping":
            return {"type": "pong", "t": data.get("t")}
        else:
            return {"type": "error", "message": f"unknown message type {kind!r}"}
        return None

    async def _push_state(self, connection: ServerConnection, client_id: int) -> None:
        with contextlib.suppress(websockets.exceptions.ConnectionClosed):
            while True:
                driver = self.hub.driver
                state = {
                    "type": "state",
                    **self._state(),
                    "driver": driver.name if driver else None,
                    "you_drive": driver is not None and driver.client_id == client_id,
                    "clients": len(self.hub.clients),
                }
                await connection.send(json.dumps(state))
                await asyncio.sleep(STATE_PERIOD_S)


__all__ = ["STATE_PERIOD_S", "TELEOP_FRAME_PATH", "TELEOP_SOCKET", "TeleopSocket"]
