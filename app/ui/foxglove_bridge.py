"""A live chair in Foxglove: ``followme demo|run --foxglove [HOST:]PORT``.

A Foxglove WebSocket server (``foxglove-sdk``'s, protocol ``foxglove.sdk.v1`` /
``foxglove.websocket.v1``) in the UI process, fed from the same tick ring the UI's panels read, so it
can never make the chair's loop late (the core does not know it exists). It streams:

- **what a session records, as a session records it**: every topic of :data:`recorder.schemas.TOPICS`
  with the session's schema text (``ros2msg``) and the same CDR bytes (:class:`recorder.schemas.TickEncoder`,
  the writer's own encoder), each message at its tick's stamp; events arrive with the core's status
  pushes (up to 0.2 s after their tick). A layout made on a live chair therefore works on a recorded
  session, and the reverse;
- **the 3D scene** (:mod:`app.interop.foxglove_scene`): ``/followme/scene`` (``foxglove.SceneUpdate``)
  and ``/followme/transforms`` (``foxglove.FrameTransforms``), every second tick (25 Hz, as the UI's
  scene), with the chair where the UI's scene puts it (ground truth, else dead reckoning), and the
  leader's distance and angular offset (``/followme/leader_offset``, JSON).

Viewers only: the server advertises no capability (no client publishing, services or parameters), so
nothing a Foxglove client sends reaches anything. On loopback it binds the port asked for; off loopback
the SDK server binds ``127.0.0.1`` and a :class:`~app.ui.foxglove_relay.TokenRelay` admits clients on
the asked address only with the UI's access token.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import foxglove
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.websocket import WebSocketServer

from app.interop.foxglove_scene import (
    OFFSET_SCHEMA,
    OFFSET_TOPIC,
    SCENE_EVERY_TICKS,
    SCENE_TOPIC,
    TRANSFORMS_TOPIC,
    FoxgloveScene,
    RadioView,
    SceneFrame,
    leader_offset,
)
from app.sim.geometry import RadioMount, estimate_leader
from app.ui.addresses import is_loopback
from app.ui.foxglove_relay import TokenRelay
from app.ui.state import LiveState
from recorder.model import Event, Tick
from recorder.schemas import EVENTS_TOPIC, MESSAGE_ENCODING, SCHEMA_ENCODING, TOPICS, TickEncoder, schema_text

log = logging.getLogger(__name__)


class FoxgloveServeError(OSError):
    """The Foxglove server could not listen where it was asked to (the message names the address)."""


@dataclass(frozen=True)
class FoxgloveEndpoint:
    """Where the Foxglove server listens: ``--foxglove [HOST:]PORT`` (host 127.0.0.1 by default)."""

    host: str = "127.0.0.1"
    port: int = 8765

    @classmethod
    def parse(cls, text: str) -> FoxgloveEndpoint:
        """``"8765"``, ``"0.0.0.0:8765"`` or ``"[::]:8765"`` (``ValueError`` naming what is wrong)."""
        host, sep, port_text = text.rpartition(":")
        host = host.strip("[]") if sep else "127.0.0.1"
        try:
            port = int(port_text)
        except ValueError:
            raise ValueError(
                f"--foxglove {text!r}: expected [HOST:]PORT, e.g. 8765 or 0.0.0.0:8765"
            ) from None
        if not 0 <= port <= 65535:
            raise ValueError(f"--foxglove {text!r}: port {port} is not between 0 and 65535")
        return cls(host or "127.0.0.1", port)

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)


class FoxgloveBridge:
    """The Foxglove server of a live UI: a tick sink and an event sink of its :class:`CoreClient`."""

    def __init__(
        self,
        endpoint: FoxgloveEndpoint,
        mounts: tuple[RadioMount, RadioMount],
        state: LiveState,
        *,
        token: str | None,
        fresh_s: float = 0.15,
    ) -> None:
        if not endpoint.loopback and not token:
            raise ValueError(
                f"--foxglove {endpoint.host}:{endpoint.port} is off the loopback interface and has no "
                "access token: serve it with one (--token, or let followme generate it)"
            )
        self.endpoint = endpoint
        self.token = token if not endpoint.loopback else None
        self.state = state
        self.mounts = mounts
        self.fresh_s = fresh_s
        self.scene = FoxgloveScene(mounts)
        self.context = foxglove.Context()
        self._encoder = TickEncoder()
        self._events_encoder = TickEncoder()  # the event sink runs on another thread than the ticks
        self._channels = {
            spec.name: foxglove.Channel(
                spec.name,
                schema=foxglove.Schema(
                    name=spec.msgtype, encoding=SCHEMA_ENCODING, data=schema_text(spec.msgtype).encode()
                ),
                message_encoding=MESSAGE_ENCODING,
                context=self.context,
            )
            for spec in TOPICS
        }
        self._scene = SceneUpdateChannel(SCENE_TOPIC, context=self.context)
        self._transforms = FrameTransformsChannel(TRANSFORMS_TOPIC, context=self.context)
        self._offset = foxglove.Channel(OFFSET_TOPIC, schema=OFFSET_SCHEMA, context=self.context)
        self._server: WebSocketServer | None = None
        self._relay: TokenRelay | None = None
        self.port = endpoint.port
        """The port clients connect to (the one bound, when 0 was asked for)."""

    def start(self) -> None:
        """Serve (``OSError`` naming the address if it cannot be bound)."""
        direct = self.token is None
        host = self.endpoint.host if direct else "127.0.0.1"
        port = self.endpoint.port if direct else 0
        try:
            self._server = foxglove.start_server(
                name="followme", host=host, port=port, capabilities=[], context=self.context
            )
        except Exception as exc:  # the SDK raises its own error type for a taken port
            raise FoxgloveServeError(f"--foxglove: cannot serve on {host}:{port}: {exc}") from exc
        self.port = self._server.port
        if not direct:
            assert self.token is not None
            self._relay = TokenRelay(self.endpoint.host, self.endpoint.port, self._server.port, self.token)
            try:
                self._relay.start()
            except OSError as exc:
                self._server.stop()
                raise FoxgloveServeError(
                    f"--foxglove: cannot serve on {self.endpoint.host}:{self.endpoint.port}: "
                    f"{exc.strerror or exc}"
                ) from exc
            self.port = self._relay.port

    def url(self, host: str | None = None) -> str:
        """The address a Foxglove user opens (with the token off loopback)."""
        shown = host or ("127.0.0.1" if self.endpoint.host in ("", "0.0.0.0", "::") else self.endpoint.host)
        if ":" in shown:
            shown = f"[{shown}]"
        query = f"/?token={self.token}" if self.token else ""
        return f"ws://{shown}:{self.port}{query}"

    def close(self) -> None:
        if self._relay is not None:
            self._relay.close()
        if self._server is not None:
            self._server.stop()
            self._server = None

    # -- sinks -----------------------------------------------------------------------------------------

    def on_tick(self, tick: Tick) -> None:
        for topic, data in self._encoder.encode(tick):
            self._channels[topic].log(data, log_time=tick.stamp_ns)
        if tick.index % SCENE_EVERY_TICKS == 0:
            frame = self.frame(tick)
            self._transforms.log(self.scene.transforms(frame), log_time=tick.stamp_ns)
            self._scene.log(self.scene.update(frame), log_time=tick.stamp_ns)
            self._offset.log(leader_offset(frame), log_time=tick.stamp_ns)

    def on_events(self, events: list[Event]) -> None:
        channel = self._channels[EVENTS_TOPIC]
        for event in events:
            channel.log(self._events_encoder.encode_event(event, event.stamp_ns), log_time=event.stamp_ns)

    def frame(self, tick: Tick) -> SceneFrame:
        """The scene of ``tick``, with the chair where the UI's scene has it."""
        pose = self.state.chair_pose
        radios = tuple(
            RadioView(
                r.range_m,
                r.aoa_rad,
                r.range_valid and r.age_s <= self.fresh_s,
                r.range_valid and r.aoa_valid and r.age_s <= self.fresh_s,
            )
            for r in tick.observation.radios
        )
        truth = tick.truth
        return SceneFrame(
            stamp_ns=tick.stamp_ns,
            chair=(pose.x, pose.y, pose.yaw),
            radios=(radios[0], radios[1]),
            estimate=estimate_leader(tick.observation, self.mounts, max_age_s=self.fresh_s),
            leader=(truth.leader.x, truth.leader.y) if truth is not None else None,
        )


__all__ = ["FoxgloveBridge", "FoxgloveEndpoint", "FoxgloveServeError"]
