"""The session's message types and their CDR serialization, apart from any storage.

A session is a ROS 2 bag in all but name: MCAP profile ``ros2``, schemas in ``ros2msg`` text, messages in
CDR. That makes it readable by rosbags, Foxglove and ``ros2 bag`` without followme installed, which is
the point: the data outlives the tool. Standard types are used where one fits (``TwistStamped`` for
commands, ``PoseStamped`` for ground truth); three own types in the package ``followme_msgs`` carry
what no standard type does (a UWB range + angle of arrival with validity, the loop's per-tick state,
and session events).

Serialization is rosbags' generated ``serialize_cdr``. The encoder keeps one message object per topic
and mutates it for each tick instead of building nested objects anew: that halves the cost per message
(measured, about 90k → 180k TwistStamped/s on this machine). It is safe because the encoder belongs to
the one writer thread and every message is serialized before the object is touched again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from recorder.model import Command, Event, Pose2D, Tick, TickFlag, UwbReading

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


_INTERVENTION = int(TickFlag.INTERVENTION)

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


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """A rotation of ``yaw`` about z as ``(x, y, z, w)``; NaN stays NaN."""
    half = 0.5 * yaw
    return 0.0, 0.0, math.sin(half), math.cos(half)


class TickEncoder:
    """Turns a :class:`Tick` into ``(topic, cdr_bytes)`` pairs, the tick's state message last.

    The ``/followme/tick`` message goes last on purpose: if a crash cuts a tick's messages apart, the
    reader's rows (defined by tick messages) only contain ticks whose every message made it to disk.
    Not thread-safe: one encoder per writer thread.
    """

    def __init__(self) -> None:
        store = typestore()
        self._store = store
        t = store.types
        time_t, header_t = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        vec_t, twist_t = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Twist"]

        def header(frame: str) -> Any:
            return header_t(stamp=time_t(sec=0, nanosec=0), frame_id=frame)

        def twist() -> Any:
            return t[TWIST_STAMPED](
                header=header(BASE_FRAME),
                twist=twist_t(linear=vec_t(x=0.0, y=0.0, z=0.0), angular=vec_t(x=0.0, y=0.0, z=0.0)),
            )

        def pose() -> Any:
            return t[POSE_STAMPED](
                header=header(WORLD_FRAME),
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                    orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )

        self._uwb = [
            t[UWB_MEASUREMENT](
                header=header(frame),
                radio=i + 1,
                range=math.nan,
                aoa=math.nan,
                range_valid=False,
                aoa_valid=False,
                age=math.inf,
                received=time_t(sec=0, nanosec=0),
            )
            for i, frame in enumerate(UWB_FRAMES)
        ]
        self._human, self._controller, self._applied = twist(), twist(), twist()
        self._leader, self._chair = pose(), pose()
        self._event: Any = t[EVENT](header=header(""), kind="", detail="")
        self._tick: Any = t[TICK_STATE](
            header=header(""),
            index=0,
            mode=0,
            flags=0,
            intervention=False,
            human_valid=False,
            human_age=math.inf,
            controller_valid=False,
            lateness=0.0,
        )

    def encode(self, tick: Tick) -> list[tuple[str, bytes]]:
        """Serialize one tick; every message carries the tick's stamp in its header."""
        sec, nanosec = split_stamp(tick.stamp_ns)
        store = self._store

        def ser(msg: Any, msgtype: str) -> bytes:
            return bytes(store.serialize_cdr(msg, msgtype))

        out: list[tuple[str, bytes]] = []
        for topic, msg, reading in zip(UWB_TOPICS, self._uwb, tick.observation.radios, strict=True):
            out.append((topic, ser(self._fill_uwb(msg, reading, sec, nanosec), UWB_MEASUREMENT)))
        if tick.human is not None:
            out.append((HUMAN_TOPIC, ser(_fill_twist(self._human, tick.human, sec, nanosec), TWIST_STAMPED)))
        if tick.controller is not None:
            msg = _fill_twist(self._controller, tick.controller, sec, nanosec)
            out.append((CONTROLLER_TOPIC, ser(msg, TWIST_STAMPED)))
        out.append(
            (APPLIED_TOPIC, ser(_fill_twist(self._applied, tick.applied, sec, nanosec), TWIST_STAMPED))
        )
        if tick.truth is not None:
            msg = _fill_pose(self._leader, tick.truth.leader, sec, nanosec)
            out.append((LEADER_TOPIC, ser(msg, POSE_STAMPED)))
            out.append(
                (CHAIR_TOPIC, ser(_fill_pose(self._chair, tick.truth.chair, sec, nanosec), POSE_STAMPED))
            )
        for event in tick.events:
            out.append((EVENTS_TOPIC, ser(self._fill_event(event, sec, nanosec), EVENT)))
        out.append((TICK_TOPIC, ser(self._fill_tick(tick, sec, nanosec), TICK_STATE)))
        return out

    @staticmethod
    def _fill_uwb(msg: Any, reading: UwbReading, sec: int, nanosec: int) -> Any:
        stamp = msg.header.stamp
        stamp.sec, stamp.nanosec = sec, nanosec
        msg.range = float(reading.range_m)
        msg.aoa = float(reading.aoa_rad)
        msg.range_valid = bool(reading.range_valid)
        msg.aoa_valid = bool(reading.aoa_valid)
        msg.age = float(reading.age_s)
        msg.received.sec, msg.received.nanosec = split_stamp(reading.stamp_ns)
        return msg

    def _fill_event(self, event: Event, sec: int, nanosec: int) -> Any:
        msg = self._event
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.kind = event.kind.value
        msg.detail = event.detail
        return msg

    def _fill_tick(self, tick: Tick, sec: int, nanosec: int) -> Any:
        msg = self._tick
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.index = int(tick.index)
        msg.mode = int(tick.mode)
        msg.flags = flags = int(tick.flags)
        msg.intervention = bool(flags & _INTERVENTION)  # not tick.intervention: IntFlag ops cost µs
        msg.human_valid = tick.human is not None
        msg.human_age = float(tick.human_age_s)
        msg.controller_valid = tick.controller is not None
        msg.lateness = float(tick.lateness_s)
        return msg


def _fill_twist(msg: Any, command: Command, sec: int, nanosec: int) -> Any:
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = sec, nanosec
    msg.twist.linear.x = float(command.v)
    msg.twist.angular.z = float(command.omega)
    return msg


def _fill_pose(msg: Any, pose: Pose2D, sec: int, nanosec: int) -> Any:
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = sec, nanosec
    position, orientation = msg.pose.position, msg.pose.orientation
    position.x, position.y = float(pose.x), float(pose.y)
    _, _, orientation.z, orientation.w = yaw_to_quaternion(float(pose.yaw))
    return msg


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
