"""A Foxglove WebSocket client for tests: the protocol's client side, decoding by the advertised schemas.

It offers ``foxglove.sdk.v1`` and ``foxglove.websocket.v1``, as Foxglove's app does (foxglove-sdk's
server picks the first; it refuses a client that offers only the older one),
reads ``serverInfo`` and ``advertise``, subscribes, and decodes each binary ``Message Data`` frame
(opcode 1: subscription id u32, log time u64, payload) with nothing but what the server advertised:
``ros2msg`` schemas through rosbags' parser and CDR deserializer, ``protobuf`` schemas (a base64
``FileDescriptorSet``) through google.protobuf's descriptor pool. So a test passes only if a client
that knows nothing about followme can read what the server sends.
"""

from __future__ import annotations

import base64
import json
import re
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
_DATA = struct.Struct("<BIQ")


@dataclass
class Received:
    topic: str
    log_time: int
    payload: bytes


@dataclass
class FoxgloveClient:
    url: str
    subprotocol: str = ""
    """The one the server chose."""
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    texts: list[dict[str, Any]] = field(default_factory=list)
    _ws: ClientConnection | None = None
    _subscriptions: dict[int, str] = field(default_factory=dict)

    def __enter__(self) -> FoxgloveClient:
        self._ws = connect(self.url, subprotocols=list(SUBPROTOCOLS), open_timeout=10)  # type: ignore[arg-type]
        self.subprotocol = str(self._ws.subprotocol)
        deadline = time.monotonic() + 10
        while not (self.server_info and self.channels) and time.monotonic() < deadline:
            self._take(self._ws.recv(timeout=10))
        return self

    def __exit__(self, *_: object) -> None:
        assert self._ws is not None
        self._ws.close()

    def send(self, message: dict[str, Any]) -> None:
        assert self._ws is not None
        self._ws.send(json.dumps(message))

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub = len(self._subscriptions) + 1
            self._subscriptions[sub] = topic
            subs.append({"id": sub, "channelId": self.channels[topic]["id"]})
        self.send({"op": "subscribe", "subscriptions": subs})

    def receive(self, seconds: float) -> list[Received]:
        assert self._ws is not None
        out: list[Received] = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                frame = self._ws.recv(timeout=left)
            except TimeoutError:
                break
            got = self._take(frame)
            if got is not None:
                out.append(got)
        return out

    def _take(self, frame: str | bytes) -> Received | None:
        if isinstance(frame, str):
            message = json.loads(frame)
            if message["op"] == "serverInfo":
                self.server_info = message
            elif message["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in message["channels"]})
            else:
                self.texts.append(message)
            return None
        if frame[0] != 1:
            return None
        _, sub, log_time = _DATA.unpack_from(frame)
        return Received(self._subscriptions[sub], log_time, bytes(frame[_DATA.size :]))

    # -- decoding by the advertised schema -------------------------------------------------------------

    def decode(self, message: Received) -> Any:
        channel = self.channels[message.topic]
        if channel["schemaEncoding"] == "ros2msg":
            assert channel["encoding"] == "cdr"
            store = _ros2_store(channel["schemaName"], channel["schema"])
            return store.deserialize_cdr(message.payload, channel["schemaName"])
        assert channel["schemaEncoding"] == "protobuf" and channel["encoding"] == "protobuf"
        schema = base64.b64decode(channel["schema"])  # the protocol sends binary schemas in base64
        return protobuf_class(channel["schemaName"], schema).FromString(message.payload)


def _ros2_store(name: str, text: str) -> Any:
    """A typestore holding ``name`` and its dependencies, parsed from the concatenated ``ros2msg`` text."""
    store = get_typestore(Stores.EMPTY)
    sections = re.split(r"^=+\s*$", text, flags=re.MULTILINE)
    types: dict[str, Any] = {}
    types.update(get_types_from_msg(sections[0], name))
    for section in sections[1:]:
        header, _, body = section.strip("\n").partition("\n")
        assert header.startswith("MSG: "), header
        types.update(get_types_from_msg(body, header.removeprefix("MSG: ").strip()))
    store.register(types)
    return store


def protobuf_class(name: str, descriptor_set: bytes) -> Any:
    """The message class ``name`` from a serialized ``FileDescriptorSet`` (what a protobuf schema holds)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(descriptor_set).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
