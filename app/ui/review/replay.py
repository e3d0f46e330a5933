"""The replayed scene: the live scene's nodes (:class:`app.ui.scene.SceneView`) drawn at the playhead.

Everything per tick is precomputed by :func:`app.review.session.open_review`, so a frame is a few
array lookups: the recorded tick (its radios' circles and rays exactly as they were seen, the
policy's intended path), the chair's pose, the leader's true and estimated positions, and trails of
the last :data:`TRAIL_S` seconds up to the playhead. The whole paths of the chair and the leader are
drawn as faint dots once per session, so a jump lands somewhere the eye already knows.
"""

from __future__ import annotations

import numpy as np
import viser

from app.review.session import ReviewSession
from app.sim.geometry import RadioMount
from app.ui.scene import SceneView, Trails
from recorder.model import TICK_PERIOD_S, Pose2D

TRAIL_S = 30.0
TRAIL_STEP = 5
"""Trail points are every 5th tick (10 per second), as in the live scene."""
PATH_POINTS = 3000
"""The faint whole-session paths are thinned to about this many dots."""


def _points(xy: np.ndarray) -> list[tuple[float, float]]:
    finite = xy[np.isfinite(xy).all(axis=1)]
    return [(float(x), float(y)) for x, y in finite]


def _dots(points: list[tuple[float, float]], z: float = 0.01) -> np.ndarray:
    if not points:
        return np.zeros((1, 3), dtype=np.float32)
    xy = np.asarray(points, dtype=np.float32)
    return np.concatenate([xy, np.full((len(xy), 1), z, dtype=np.float32)], axis=1)


class ReplayScene(SceneView):
    def __init__(self, server: viser.ViserServer, mounts: tuple[RadioMount, RadioMount]) -> None:
        super().__init__(server, mounts)
        scene = server.scene
        # Dots, not lines: a software-rendered browser draws thousands of points in a fraction of the
        # time it needs for as many screen-space line segments, and the paths are only a backdrop.
        self._path_chair = scene.add_point_cloud(
            "/world/path_chair",
            points=_dots([]),
            colors=(150, 165, 205),
            point_size=0.03,
            point_shape="circle",
        )
        self._path_leader = scene.add_point_cloud(
            "/world/path_leader",
            points=_dots([]),
            colors=(150, 150, 150),
            point_size=0.03,
            point_shape="circle",
        )
        self.review: ReviewSession | None = None

    def load(self, review: ReviewSession) -> None:
        self.review = review
        self.set_mounts(review.mounts)
        step = max(1, len(review) // PATH_POINTS)
        self._path_chair.points = _dots(_points(review.chair_pose[::step, :2]))
        self._path_leader.points = _dots(_points(review.leader_true[::step]))

    def trails(self, row: int) -> Trails:
        review = self.review
        assert review is not None
        first = max(0, row - round(TRAIL_S / TICK_PERIOD_S))
        rows = slice(first, row + 1, TRAIL_STEP)
        return {
            "chair": _points(review.chair_pose[rows, :2]),
            "leader": _points(review.leader_true[rows]),
            "estimate": _points(review.leader_estimate[rows]),
        }

    def show(self, row: int) -> None:
        review = self.review
        if review is None:
            return
        tick = review.arrays.tick(row)
        x, y, yaw = review.chair_pose[row]
        pose = Pose2D(float(x), float(y), float(yaw))
        self.draw(tick, pose, self.leader_estimate(tick, pose), self.trails(row))


__all__ = ["ReplayScene"]
