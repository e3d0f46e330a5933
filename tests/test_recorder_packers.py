"""The struct packers write exactly the bytes rosbags' own CDR serializer writes, for any values."""

from __future__ import annotations

import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from recorder.model import Command, Mode, Observation, Pose2D, Tick, TickFlag, UwbReading
from recorder.packers import PoseStampedPacker, TickStatePacker, TwistStampedPacker, UwbMeasurementPacker
from recorder.schemas import POSE_STAMPED, TICK_STATE, TWIST_STAMPED, UWB_MEASUREMENT, typestore

STORE = typestore()
T = STORE.types
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
secs = st.integers(min_value=0, max_value=2**31 - 1)
nanos = st.integers(min_value=0, max_value=999_999_999)
frames = st.sampled_from(["", "world", "base_link", "uwb_1", "a_longer_frame_name_x"])


def header(sec: int, nanosec: int, frame: str) -> Any:
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame
    )


def reference(msg: Any, msgtype: str) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msgtype))


def same_bytes(ours: bytes, theirs: bytes) -> bool:
    return ours == theirs  # NaN payloads compare as bytes, so this is exact


@settings(max_examples=200, deadline=None)
@given(secs, nanos, frames, floats, floats)
def test_twist_stamped(sec: int, nanosec: int, frame: str, v: float, omega: float) -> None:
    vec = T["geometry_msgs/msg/Vector3"]
    msg = T[TWIST_STAMPED](
        header=header(sec, nanosec, frame),
        twist=T["geometry_msgs/msg/Twist"](linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=omega)),
    )
    assert same_bytes(
        TwistStampedPacker(frame).pack(sec, nanosec, Command(v, omega)), reference(msg, TWIST_STAMPED)
    )


@settings(max_examples=200, deadline=None)
@given(secs, nanos, frames, floats, floats, floats)
def test_pose_stamped(sec: int, nanosec: int, frame: str, x: float, y: float, yaw: float) -> None:
    _, _, qz, qw = (
        (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
        if math.isfinite(yaw)
        else (0, 0, math.nan, math.nan)
    )
    msg = T[POSE_STAMPED](
        header=header(sec, nanosec, frame),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=qz, w=qw),
        ),
    )
    assert same_bytes(
        PoseStampedPacker(frame).pack(sec, nanosec, Pose2D(x, y, yaw)), reference(msg, POSE_STAMPED)
    )


@settings(max_examples=200, deadline=None)
@given(
    secs, nanos, frames, st.integers(1, 2), floats, floats, st.booleans(), st.booleans(), floats, secs, nanos
)
def test_uwb_measurement(
    sec: int,
    nanosec: int,
    frame: str,
    radio: int,
    range_m: float,
    aoa: float,
    range_valid: bool,
    aoa_valid: bool,
    age: float,
    rsec: int,
    rnano: int,
) -> None:
    msg = T[UWB_MEASUREMENT](
        header=header(sec, nanosec, frame),
        radio=radio,
        range=range_m,
        aoa=aoa,
        range_valid=range_valid,
        aoa_valid=aoa_valid,
        age=age,
        received=T["builtin_interfaces/msg/Time"](sec=rsec, nanosec=rnano),
    )
    reading = UwbReading(range_m, aoa, range_valid, aoa_valid, age, rsec * 1_000_000_000 + rnano)
    assert same_bytes(
        UwbMeasurementPacker(frame, radio).pack(sec, nanosec, reading), reference(msg, UWB_MEASUREMENT)
    )


@settings(max_examples=200, deadline=None)
@given(
    secs,
    nanos,
    st.integers(0, 2**63 - 1),
    st.sampled_from(list(Mode)),
    st.integers(0, 2**10 - 1),
    st.booleans(),
    floats,
    st.booleans(),
    floats,
)
def test_tick_state(
    sec: int,
    nanosec: int,
    index: int,
    mode: Mode,
    flags: int,
    has_human: bool,
    human_age: float,
    has_controller: bool,
    lateness: float,
) -> None:
    tick = Tick(
        index=index,
        stamp_ns=0,
        mode=mode,
        observation=Observation(),
        applied=Command(),
        human=Command() if has_human else None,
        human_age_s=human_age,
        controller=Command() if has_controller else None,
        flags=TickFlag(flags),
        lateness_s=lateness,
    )
    msg = T[TICK_STATE](
        header=header(sec, nanosec, ""),
        index=index,
        mode=int(mode),
        flags=flags,
        intervention=bool(flags & TickFlag.INTERVENTION),
        human_valid=has_human,
        human_age=human_age,
        controller_valid=has_controller,
        lateness=lateness,
    )
    assert same_bytes(TickStatePacker("").pack(sec, nanosec, tick), reference(msg, TICK_STATE))
