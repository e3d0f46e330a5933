"""The 3D scene: chair, radios, what each radio measures, the leader, trails and a ground grid.

World frame as in ``app.sim.geometry`` (x forward at the start, y left, z up). The chair's node carries
its pose; each radio's node sits at its mount, so its range circle (a unit circle scaled by the range)
and its angle-of-arrival ray are drawn in the radio's own frame exactly as the radio reports them. A
reading is green when valid and fresh, amber when valid but older than the safety layer's limit and
red when invalid. In shadow and autonomous mode the policy's intended path (its command held for 2 s)
is drawn in green ahead of the chair.

What the view follows (the "Follow" dropdown): **chair and leader** (the live UI's default) shifts the
world so their midpoint stays at the origin and backs each browser's camera off as they draw apart
(:mod:`app.ui.camera`); **chair** shifts it so the chair stays at the origin (the review's default),
which keeps the camera on it whatever the user does with the view; **nothing** leaves the world put.
"""

from __future__ import annotations

import math

import numpy as np
import viser

from app.sim.geometry import RadioMount, chair_to_world, estimate_leader
from app.ui.camera import Centre, Framings
from app.ui.state import LiveState
from recorder.model import Command, Pose2D, Tick, UwbReading

GREEN = (46, 160, 67)
AMBER = (230, 140, 20)
RED = (210, 40, 40)
_CIRCLE_SEGMENTS = 72


def _yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


def _unit_circle() -> np.ndarray:
    angles = np.linspace(0.0, 2.0 * math.pi, _CIRCLE_SEGMENTS + 1)
    points = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    return np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)


def polyline(points: list[tuple[float, float]], z: float = 0.02) -> np.ndarray:
    if len(points) < 2:
        points = [(0.0, 0.0), (0.0, 0.0)]
    arr = np.asarray(points, dtype=np.float32)
    xyz = np.concatenate([arr, np.full((len(arr), 1), z, dtype=np.float32)], axis=1)
    return np.stack([xyz[:-1], xyz[1:]], axis=1)


def _colour_array(colour: tuple[int, int, int], segments: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(colour, dtype=np.uint8), (segments, 2, 3)).copy()


def _show(handle: viser.SceneNodeHandle, visible: bool) -> None:
    if handle.visible != visible:  # an unchanged property still costs a message
        handle.visible = visible


INTENDED_S = 2.0
"""How far ahead the policy's intended path is drawn: its current command held this long."""


def intended_path(pose: Pose2D, command: Command, seconds: float = INTENDED_S) -> list[tuple[float, float]]:
    """Where the chair would go holding ``command`` for ``seconds`` (unicycle, 0.1 s steps)."""
    x, y, yaw = pose.x, pose.y, pose.yaw
    points = [(x, y)]
    dt = 0.1
    for _ in range(round(seconds / dt)):
        yaw += command.omega * dt
        x += command.v * math.cos(yaw) * dt
        y += command.v * math.sin(yaw) * dt
        points.append((x, y))
    return points


def reading_colour(reading: UwbReading, max_age_s: float) -> tuple[int, int, int]:
    if not reading.range_valid:
        return RED
    return GREEN if reading.age_s <= max_age_s else AMBER


Trails = dict[str, list[tuple[float, float]]]
"""World-frame polylines by name: ``chair``, ``leader`` (truth) and ``estimate``."""

FOLLOW_BOTH = "chair and leader"
FOLLOW_CHAIR = "chair"
FOLLOW_NOTHING = "nothing"
FOLLOW_OPTIONS = (FOLLOW_BOTH, FOLLOW_CHAIR, FOLLOW_NOTHING)
CHAIR_Z = 0.25
LEADER_Z = 0.9


class SceneView:
    """The scene's nodes, and :meth:`draw`, which shows one tick at one chair pose.

    The live panel (:class:`ScenePanel`) draws the newest tick; the session review draws whatever
    tick its playhead is on. Only what changed is sent to the browser.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        mounts: tuple[RadioMount, RadioMount],
        *,
        fresh_s: float = 0.15,
        follow: str = FOLLOW_CHAIR,
    ) -> None:
        self.mounts = mounts
        self.fresh_s = fresh_s
        scene = server.scene
        scene.set_up_direction("+z")
        # Plain lights, no environment map and no shadows: on a tablet or in a software-rendered browser
        # a shadowed, image-lit frame costs hundreds of milliseconds, and the page (with the teleop panel
        # in it) would answer keys that late.
        scene.configure_environment_map(hdri=None)
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        if follow == FOLLOW_BOTH:
            # Behind, above and a little to the left, looking at the midpoint: a leader walking on
            # ahead drifts up and to the left, away from the control panel on the right.
            server.initial_camera.position = (-7.0, 2.5, 6.0)
            server.initial_camera.look_at = (0.0, 0.0, 0.0)
        else:  # behind and above the chair, looking a little ahead of it
            server.initial_camera.position = (-5.0, -3.0, 5.5)
            server.initial_camera.look_at = (1.5, 0.0, 0.0)
        self.follow = server.gui.add_dropdown(
            "Follow",
            FOLLOW_OPTIONS,
            initial_value=follow,
            hint="chair and leader: both stay in view, the camera backs off as they part; chair: the "
            "chair stays at the centre; nothing: the world stays put",
        )
        self.centre = Centre()
        self.framings = Framings(server)
        self._world = scene.add_frame("/world", show_axes=False)
        self.grid = scene.add_grid(
            "/world/grid", width=60.0, height=60.0, cell_size=1.0, section_size=5.0, shadow_opacity=0.0
        )
        self._chair = scene.add_frame("/chair", show_axes=False)
        scene.add_box(
            "/chair/body", color=(90, 110, 160), dimensions=(0.9, 0.6, 0.5), position=(0.0, 0.0, 0.25)
        )
        scene.add_arrows(
            "/chair/heading",
            points=np.array([[[0.3, 0.0, 0.55], [0.9, 0.0, 0.55]]], dtype=np.float32),
            colors=(30, 30, 30),
            shaft_radius=0.03,
            head_radius=0.07,
            head_length=0.12,
        )
        circle = _unit_circle()
        self._radios: list[tuple[viser.LineSegmentsHandle, viser.LineSegmentsHandle, viser.BoxHandle]] = []
        self._radio_frames: list[viser.FrameHandle] = []
        for k, mount in enumerate(mounts, start=1):
            name = f"/chair/radio{k}"
            self._radio_frames.append(
                scene.add_frame(
                    name, show_axes=False, position=(mount.x, mount.y, 0.5), wxyz=_yaw_quaternion(mount.yaw)
                )
            )
            box = scene.add_box(
                f"{name}/device",
                color=GREEN,
                dimensions=(0.08, 0.08, 0.04),
                cast_shadow=False,
                receive_shadow=False,
            )
            ring = scene.add_line_segments(
                f"{name}/range", points=circle, colors=GREEN, thickness=2.0, thickness_units="screen"
            )
            ray = scene.add_line_segments(
                f"{name}/aoa",
                points=np.zeros((1, 2, 3), dtype=np.float32),
                colors=GREEN,
                thickness=3.0,
                thickness_units="screen",
            )
            self._radios.append((ring, ray, box))
        self._estimate = scene.add_icosphere(
            "/world/estimate", radius=0.12, color=(240, 120, 20), cast_shadow=False, receive_shadow=False
        )
        self._leader = scene.add_icosphere(
            "/world/leader",
            radius=0.15,
            color=(40, 40, 40),
            visible=False,
            cast_shadow=False,
            receive_shadow=False,
        )
        self._trail_chair = scene.add_line_segments(
            "/world/trail_chair",
            points=polyline([]),
            colors=(90, 110, 160),
            thickness=2.0,
            thickness_units="screen",
        )
        self._trail_leader = scene.add_line_segments(
            "/world/trail_leader",
            points=polyline([]),
            colors=(40, 40, 40),
            thickness=2.0,
            thickness_units="screen",
        )
        self._trail_estimate = scene.add_line_segments(
            "/world/trail_estimate",
            points=polyline([]),
            colors=(240, 120, 20),
            thickness=1.5,
            thickness_units="screen",
        )
        self._intended = scene.add_line_segments(
            "/world/intended",
            points=polyline([]),
            colors=(40, 160, 90),
            thickness=3.0,
            thickness_units="screen",
            visible=False,
        )
        self._colours: list[tuple[int, int, int] | None] = [None, None]

    def set_mounts(self, mounts: tuple[RadioMount, RadioMount]) -> None:
        """Move the radios to ``mounts`` (a recording says where its radios sat)."""
        self.mounts = mounts
        for frame, mount in zip(self._radio_frames, mounts, strict=True):
            frame.position = (mount.x, mount.y, 0.5)
            frame.wxyz = _yaw_quaternion(mount.yaw)

    def leader_estimate(self, tick: Tick, pose: Pose2D) -> tuple[float, float] | None:
        """The radios' fused estimate of the leader, in the world frame (``None``: no fix)."""
        estimate = estimate_leader(tick.observation, self.mounts, max_age_s=self.fresh_s)
        if estimate is None:
            return None
        return chair_to_world(pose.x, pose.y, pose.yaw, *estimate)

    def draw(
        self,
        tick: Tick,
        pose: Pose2D,
        estimate: tuple[float, float] | None,
        trails: Trails | None = None,
    ) -> None:
        """Show ``tick`` with the chair at ``pose``; ``trails`` replaces the trails when given."""
        leader = (tick.truth.leader.x, tick.truth.leader.y) if tick.truth is not None else estimate
        offset = self._offset(pose, leader)
        self._world.position = (offset[0], offset[1], 0.0)
        self._chair.position = (pose.x + offset[0], pose.y + offset[1], 0.0)
        self._chair.wxyz = _yaw_quaternion(pose.yaw)
        self._update_radios(tick)
        if estimate is not None:
            self._estimate.position = (estimate[0], estimate[1], 0.9)
            _show(self._estimate, True)
        else:
            _show(self._estimate, False)
        if tick.controller is not None and tick.controller.finite:
            self._intended.points = polyline(intended_path(pose, tick.controller), z=0.05)
            _show(self._intended, True)
        else:
            _show(self._intended, False)
        if tick.truth is not None:
            self._leader.position = (tick.truth.leader.x, tick.truth.leader.y, 0.9)
        _show(self._leader, tick.truth is not None)
        if trails is not None:
            self._trail_chair.points = polyline(trails.get("chair", []))
            self._trail_leader.points = polyline(trails.get("leader", []))
            self._trail_estimate.points = polyline(trails.get("estimate", []), z=0.03)

    def _offset(self, pose: Pose2D, leader: tuple[float, float] | None) -> tuple[float, float]:
        """How far the world is shifted for what the view follows; backs the cameras off for both."""
        follow = self.follow.value
        if follow == FOLLOW_CHAIR:
            return (-pose.x, -pose.y)
        if follow != FOLLOW_BOTH:
            self.centre.reset()
            return (0.0, 0.0)
        target = (pose.x, pose.y) if leader is None else ((pose.x + leader[0]) / 2, (pose.y + leader[1]) / 2)
        cx, cy = self.centre.update(target)
        points = [np.array([pose.x - cx, pose.y - cy, CHAIR_Z])]
        if leader is not None:
            points.append(np.array([leader[0] - cx, leader[1] - cy, LEADER_Z]))
        self.framings.frame(points)
        return (-cx, -cy)

    def _update_radios(self, tick: Tick) -> None:
        for k, (reading, (ring, ray, box)) in enumerate(
            zip(tick.observation.radios, self._radios, strict=True)
        ):
            colour = reading_colour(reading, self.fresh_s)
            if colour != self._colours[k]:  # only changes travel to the browser
                self._colours[k] = colour
                box.color = colour
                ring.colors = _colour_array(colour, _CIRCLE_SEGMENTS)
                ray.colors = _colour_array(colour, 1)
            if reading.range_valid and math.isfinite(reading.range_m):
                ring.scale = max(reading.range_m, 1e-3)
                _show(ring, True)
            else:
                _show(ring, False)
            if reading.range_valid and reading.aoa_valid:
                r = reading.range_m
                a = reading.aoa_rad
                ray.points = np.array(
                    [[[0.0, 0.0, 0.0], [r * math.cos(a), r * math.sin(a), 0.0]]], dtype=np.float32
                )
                _show(ray, True)
            else:
                _show(ray, False)


class ScenePanel(SceneView):
    """The live scene: the newest tick, updated from the UI thread at 20-30 Hz."""

    def __init__(
        self,
        server: viser.ViserServer,
        state: LiveState,
        mounts: tuple[RadioMount, RadioMount],
        *,
        fresh_s: float = 0.15,
    ) -> None:
        super().__init__(server, mounts, fresh_s=fresh_s, follow=FOLLOW_BOTH)
        self.state = state
        self._frames = 0

    def update(self) -> None:
        tick = self.state.tick
        if tick is None:
            return
        pose = self.state.chair_pose
        estimate = self.leader_estimate(tick, pose)
        if estimate is not None and tick.index % 5 == 0:
            self.state.add_estimate(*estimate)
        self._frames += 1
        self.draw(tick, pose, estimate, self.state.trails() if self._frames % 5 == 0 else None)


__all__ = [
    "FOLLOW_BOTH",
    "FOLLOW_CHAIR",
    "FOLLOW_NOTHING",
    "FOLLOW_OPTIONS",
    "ScenePanel",
    "SceneView",
    "Trails",
    "reading_colour",
]
