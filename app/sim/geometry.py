"""Planar geometry shared by the simulator, the synthetic demonstrator and the UI.

Frames follow REP 103: the *world* frame is fixed (the chair starts at its origin facing +x); the *chair*
frame rides on the chair, origin at the centre of its drive axle (the point a unicycle model rotates
about), x forward, y to the left. A radio's own frame sits at its mount: its boresight is its x axis,
and the angle of arrival it reports is the bearing of the tag in that frame, positive to its left.

Everything here works on plain floats with :mod:`math`: it runs inside the 50 Hz loop, where a numpy call
on a scalar costs more than the arithmetic itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from recorder.model import Observation

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """Wrap an angle to ``(-pi, pi]`` (radians)."""
    if -math.pi < angle <= math.pi:
        return angle
    wrapped = math.fmod(angle + math.pi, _TWO_PI)
    if wrapped <= 0.0:
        wrapped += _TWO_PI
    return wrapped - math.pi


def chair_to_world(
    chair_x: float, chair_y: float, chair_yaw: float, px: float, py: float
) -> tuple[float, float]:
    """A point given in the chair frame, expressed in the world frame."""
    c = math.cos(chair_yaw)
    s = math.sin(chair_yaw)
    return chair_x + c * px - s * py, chair_y + s * px + c * py


def world_to_chair(
    chair_x: float, chair_y: float, chair_yaw: float, wx: float, wy: float
) -> tuple[float, float]:
    """A point given in the world frame, expressed in the chair frame (the inverse of ``chair_to_world``)."""
    c = math.cos(chair_yaw)
    s = math.sin(chair_yaw)
    dx = wx - chair_x
    dy = wy - chair_y
    return c * dx + s * dy, -s * dx + c * dy


@dataclass(frozen=True, slots=True)
class RadioMount:
    """Where a radio sits on the chair: position (m) and boresight yaw (rad) in the chair frame."""

    x: float
    y: float
    yaw: float = 0.0

    def to_chair(self, range_m: float, aoa_rad: float) -> tuple[float, float]:
        """The chair-frame point a (range, angle of arrival) reading of this radio designates."""
        bearing = self.yaw + aoa_rad
        return self.x + range_m * math.cos(bearing), self.y + range_m * math.sin(bearing)

    def measure(self, px: float, py: float) -> tuple[float, float]:
        """The true (range, angle of arrival) of a chair-frame point as seen by this radio."""
        dx = px - self.x
        dy = py - self.y
        return math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - self.yaw)


DEFAULT_MOUNTS: tuple[RadioMount, RadioMount] = (RadioMount(0.35, 0.25, 0.0), RadioMount(0.35, -0.25, 0.0))
"""Radio 1 (``r1, a1``) at the chair's front-left corner, radio 2 (``r2, a2``) at its front-right corner,
0.35 m ahead of the axle and 0.25 m either side of the centre line (a 0.5 m baseline, the width of a
wheelchair's front), both facing forward. Symmetric, so mirroring a session left-right is swapping the
radios and negating the angles."""


def estimate_leader(
    observation: Observation,
    mounts: tuple[RadioMount, RadioMount] = DEFAULT_MOUNTS,
    *,
    max_age_s: float = math.inf,
    range_offset_m: float = 0.0,
) -> tuple[float, float] | None:
    """Fuse the two radios into one estimate of the tag's position in the chair frame, or ``None``.

    - A radio with a valid range and a valid angle designates a point; when both do, their mean is the
      estimate (the noise of two independent radios averages down by about 1/sqrt(2)).
    - With two valid ranges and no valid angle, the point is trilaterated from the known baseline between
      the radios, choosing the intersection in front of them (the tag of a leader is ahead). This is
      poorly conditioned sideways: a range difference error of δ moves the point by about ``r·δ/baseline``
      across, so it is a fallback, not a peer of the angle fix.
    - A single range with no angle says nothing about direction: ``None``.

    Readings older than ``max_age_s`` are ignored. ``range_offset_m`` is subtracted from every range
    first: the expected constant ranging bias, for a consumer that wants distances closer to the truth.
    """
    r0 = observation.radios[0]
    r1 = observation.radios[1]
    ok0 = r0.range_valid and r0.age_s <= max_age_s
    ok1 = r1.range_valid and r1.age_s <= max_age_s
    if not (ok0 or ok1):
        return None
    range0 = max(r0.range_m - range_offset_m, 0.0) if ok0 else 0.0
    range1 = max(r1.range_m - range_offset_m, 0.0) if ok1 else 0.0
    angle0 = ok0 and r0.aoa_valid
    angle1 = ok1 and r1.aoa_valid
    if angle0 and angle1:
        x0, y0 = mounts[0].to_chair(range0, r0.aoa_rad)
        x1, y1 = mounts[1].to_chair(range1, r1.aoa_rad)
        return 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    if angle0:
        return mounts[0].to_chair(range0, r0.aoa_rad)
    if angle1:
        return mounts[1].to_chair(range1, r1.aoa_rad)
    if ok0 and ok1:
        return trilaterate(mounts, range0, range1)
    return None


def trilaterate(mounts: tuple[RadioMount, RadioMount], range0: float, range1: float) -> tuple[float, float]:
    """The intersection of the two range circles that lies in front of the radios (chair frame).

    When noise makes the circles miss each other (or one contain the other), the closest point on the
    line through the mounts' axis is returned instead of failing: the estimate degrades, it never
    vanishes.
    """
    m0, m1 = mounts
    bx = m1.x - m0.x
    by = m1.y - m0.y
    baseline = math.hypot(bx, by)
    if baseline < 1e-9:
        raise ValueError("cannot trilaterate: the two radios are mounted at the same point")
    ux = bx / baseline
    uy = by / baseline
    along = (range0 * range0 - range1 * range1 + baseline * baseline) / (2.0 * baseline)
    along = max(-range0, min(range0, along))
    across = math.sqrt(max(range0 * range0 - along * along, 0.0))
    # The two candidates sit either side of the baseline; "in front" is the side the radios face.
    nx = -uy
    ny = ux
    front_x = math.cos(m0.yaw) + math.cos(m1.yaw)
    front_y = math.sin(m0.yaw) + math.sin(m1.yaw)
    if nx * front_x + ny * front_y < 0.0:
        nx = -nx
        ny = -ny
    return m0.x + along * ux + across * nx, m0.y + along * uy + across * ny


def polar(px: float, py: float) -> tuple[float, float]:
    """Distance and bearing (rad, positive to the left) of a chair-frame point from the chair's origin."""
    return math.hypot(px, py), math.atan2(py, px)
