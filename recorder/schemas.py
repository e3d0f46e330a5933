"""The session's message types and their CDR serialization, apart from any storage.

A session is a ROS 2 bag in all but name: MCAP profile ``ros2``, schemas in ``ros2msg`` text, messages in
CDR. That makes it readable by rosbags, Foxglove and ``ros2 bag`` without followme installed, which is
the point: the data outlives the tool. Standard types are used where one fits (``TwistStamped`` for
commands, ``PoseStamped`` for ground truth); three own types in the package ``followme_msgs`` carry
what no standard type does (a UWB range + angle of arrival with validity, the loop's per-tick state,
and session events).

The schemas and the reference serialization are rosbags' (typestore, ``serialize_cdr``). The per-tick
messages, whose layout never changes, are packed with one ``struct`` format each
(:mod:`recorder.packers`), tested byte for byte against rosbags; events go through rosbags.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from recorder.model import Event, Tick
from recorder.packers import (
    PoseStampedPacker,
    TickStatePacker,
    TwistStampedPacker,
    UwbMeasurementPacker,
    yaw_to_quaternion,
)

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"

WORLD_FRAME = "world"
BASE_FRAME = "base_link"
UWB_FRAMES = ("uwb_1", "uwb_2")

UWB_MEASUREMENT = "followme_msgs/msg/UwbMeasurement"
TICK_STATE = "followme_msgs/msg/TickState"
EVENT = "followme_msgs/msg/Event"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"

MSG_DEFINITIONS: dict[str, str] = {
    UWB_MEASUREMENT: """\
# One radio's latest reading at a tick. Invalid values are NaN with the flag False.
std_msgs/Header header              # stamp: the tick; frame_id: uwb_1 / uwb_2
uint8 radio                         # 1 or 2
float64 range                       # m, tag distance from the radio
float64 aoa                         # rad, bearing in the radio frame, positive to its left
bool range_valid
bool aoa_valid
float64 age                         # s, age of the reading at the tick (inf: never received)
builtin_interfaces/Time received    # when the reading arrived
""",
    TICK_STATE: """\
# The loop's state on one tick: who drives, what the safety layer did, how late the tick ran.
std_msgs/Header header              # stamp: the tick
uint64 index                        # tick counter since the session started
uint8 mode                          # recorder.model.Mode: 0 manual, 1 shadow, 2 autonomous, 3 baseline
uint32 flags                        # recorder.model.TickFlag bit set
bool intervention                   # the operator took over on this tick
bool human_valid                    # an operator command exists (published on /cmd_vel/human)
float64 human_age                   # s, age of the operator command (inf when none)
bool controller_valid               # the controller ran (published on /cmd_vel/controller)
float64 lateness                    # s, how late the tick started against its schedule
""",
    EVENT: """\
# Something worth a line in the session's event list.
std_msgs/Header header              # stamp: the tick on which it happened
string kind                         # recorder.model.EventKind value, e.g. "estop"
string detail                       # free text
""",
}


@dataclass(frozen=True, slots=True)
class TopicSpec:
    """One topic of a session: its name, message type, header frame and when it is written."""

    name: str
    msgtype: str
    frame_id: str
    written: str


TICK_TOPIC = "/followme/tick"
EVENTS_TOPIC = "/followme/events"
UWB_TOPICS = ("/uwb/1", "/uwb/2")
HUMAN_TOPIC = "/cmd_vel/human"
CONTROLLER_TOPIC = "/cmd_vel/controller"
APPLIED_TOPIC = "/cmd_vel/applied"
LEADER_TOPIC = "/ground_truth/leader"
CHAIR_TOPIC = "/ground_truth/chair"

TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(TICK_TOPIC, TICK_STATE, "", "every tick (last of the tick's messages)"),
    TopicSpec(UWB_TOPICS[0], UWB_MEASUREMENT, UWB_FRAMES[0], "every tick"),
    TopicSpec(UWB_TOPICS[1], UWB_MEASUREMENT, UWB_FRAMES[1], "every tick"),
    TopicSpec(HUMAN_TOPIC, TWIST_STAMPED, BASE_FRAME, "ticks with an operator command"),
    TopicSpec(CONTROLLER_TOPIC, TWIST_STAMPED, BASE_FRAME, "ticks on which a controller ran"),
    TopicSpec(APPLIED_TOPIC, TWIST_STAMPED, BASE_FRAME, "every tick"),
    TopicSpec(LEADER_TOPIC, POSE_STAMPED, WORLD_FRAME, "ticks with ground truth"),
    TopicSpec(CHAIR_TOPIC, POSE_STAMPED, WORLD_FRAME, "ticks with ground truth"),
    TopicSpec(EVENTS_TOPIC, EVENT, "", "one message per event"),
)
TOPIC_BY_NAME: dict[str, TopicSpec] = {t.name: t for t in TOPICS}


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """ROS 2 Humble's standard types plus ``followme_msgs``; built once per process (~tens of ms)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in MSG_DEFINITIONS.items():
        store.register(get_types_from_msg(text, name))
    return store


def schema_text(msgtype: str) -> str:
    """The ``ros2msg`` schema text stored in the file: the type followed by every type it uses."""
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text


def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """Nanoseconds → ``builtin_interfaces/Time`` ``(sec, nanosec)`` (floor division, so nanosec ≥ 0)."""
    return divmod(int(stamp_ns), 1_000_000_000)


class TickEncoder:
    """Turns a :class:`Tick` into ``(topic, cdr_bytes)`` pairs, the tick's state message last.

    The ``/followme/tick`` message goes last on purpose: if a crash cuts a tick's messages apart, the
    reader's rows (defined by tick messages) only contain ticks whose every message made it to disk.

    The fixed-layout messages are packed by :mod:`recorder.packers` (byte-identical to rosbags, tested);
    events, whose strings vary, by rosbags' ``serialize_cdr`` on one reused message object. Not
    thread-safe: one encoder per writer thread.
    """

    def __init__(self) -> None:
        store = typestore()
        self._store = store
        t = store.types
        stamp = t["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
        self._event: Any = t[EVENT](
            header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=""), kind="", detail=""
        )
        self._uwb = tuple(
            UwbMeasurementPacker(frame, radio) for radio, frame in enumerate(UWB_FRAMES, start=1)
        )
        self._twist = TwistStampedPacker(BASE_FRAME)
        self._pose = PoseStampedPacker(WORLD_FRAME)
        self._tick = TickStatePacker("")

    def encode(self, tick: Tick) -> list[tuple[str, bytes]]:
        """Serialize one tick; every message carries the tick's stamp in its header."""
        sec, nanosec = divmod(tick.stamp_ns, 1_000_000_000)
        radios = tick.observation.radios
        out = [
            (UWB_TOPICS[0], self._uwb[0].pack(sec, nanosec, radios[0])),
            (UWB_TOPICS[1], self._uwb[1].pack(sec, nanosec, radios[1])),
        ]
        twist = self._twist.pack
        if tick.human is not None:
            out.append((HUMAN_TOPIC, twist(sec, nanosec, tick.human)))
        if tick.controller is not None:
            out.append((CONTROLLER_TOPIC, twist(sec, nanosec, tick.controller)))
        out.append((APPLIED_TOPIC, twist(sec, nanosec, tick.applied)))
        if tick.truth is not None:
            out.append((LEADER_TOPIC, self._pose.pack(sec, nanosec, tick.truth.leader)))
            out.append((CHAIR_TOPIC, self._pose.pack(sec, nanosec, tick.truth.chair)))
        for event in tick.events:
            out.append((EVENTS_TOPIC, self._encode_event(event, sec, nanosec)))
        out.append((TICK_TOPIC, self._tick.pack(sec, nanosec, tick)))
        return out

    def encode_event(self, event: Event, stamp_ns: int) -> bytes:
        """One event as its ``/followme/events`` message, stamped ``stamp_ns``."""
        return self._encode_event(event, *split_stamp(stamp_ns))

    def _encode_event(self, event: Event, sec: int, nanosec: int) -> bytes:
        msg = self._event
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.kind = event.kind.value
        msg.detail = event.detail
        return bytes(self._store.serialize_cdr(msg, EVENT))


__all__ = [
    "APPLIED_TOPIC",
    "CHAIR_TOPIC",
    "CONTROLLER_TOPIC",
    "EVENT",
    "EVENTS_TOPIC",
    "HUMAN_TOPIC",
    "LEADER_TOPIC",
    "MESSAGE_ENCODING",
    "MSG_DEFINITIONS",
    "POSE_STAMPED",
    "PROFILE",
    "SCHEMA_ENCODING",
    "TICK_STATE",
    "TICK_TOPIC",
    "TOPICS",
    "TOPIC_BY_NAME",
    "TWIST_STAMPED",
    "UWB_MEASUREMENT",
    "UWB_TOPICS",
    "TickEncoder",
    "TopicSpec",
    "schema_text",
    "split_stamp",
    "typestore",
    "yaw_to_quaternion",
]
