"""Leader scenarios: where the person with the tag walks, deterministic per seed.

The world frame: the chair starts at the origin facing +x; the leader starts ``start_distance_m`` ahead
of it (2 m by default) at ``(s, 0)``, heading +x. Every scenario begins there.

``random`` — the paper's demonstrations (Methodology, "Demonstration Phase"): a leader walking a random
sequence of segments: forward (2–6 s at 0.5–1.4 m/s), turn left or right (an arc of 30–120° with a
radius of 2–5 m, at 0.5–1.2 m/s) and stop (1–3 s standing). The first segment is forward, a stop never
follows a stop. A person does not change speed or curvature instantly: speed ramps at 0.8 m/s²
(accelerating) and 1.0 m/s² (braking), curvature at 0.5 m⁻¹/s. 110 s by default, the length of the
paper's demonstration set, over which a good follower's distance spans about 1 to 3.4 m.

The paper's three experiments, pinned so that results compare across versions. In all three the leader
stands for ``STAND_START_S`` (1 s), walks at ``WALK_SPEED_MPS`` (1.0 m/s) with ``WALK_ACCEL_MPS2``
(1.0 m/s²) ramps from and to standstill, and stands for ``STAND_END_S`` (2 s) at the end:

- ``eight`` — two loops of ``EIGHT_RADIUS_M`` (3 m) radius meeting at the start point: first the left
  (counter-clockwise) circle centred at ``(s, 3)``, then the right (clockwise) one centred at
  ``(s, -3)``, back at ``(s, 0)`` heading +x. Extent x ∈ [s−3, s+3], y ∈ [−6, 6]; 4π·3 = 37.70 m,
  walked without stopping: 38.70 s of walking, 41.70 s in all.
- ``square`` — ``SQUARE_SIDE_M`` (8 m) sides with sharp 90° corners, counter-clockwise: corners at
  ``(s+8, 0)``, ``(s+8, 8)``, ``(s, 8)`` and back to ``(s, 0)``; 32 m. A person leading a wheelchair
  round a sharp corner stops and turns on the spot, so the leader brakes to a stop at each of the three
  corners, turns 90° left in place over ``SQUARE_CORNER_PAUSE_S`` (1 s) and walks on: 4 × 9 s of
  walking + 3 s of turning, 42 s in all.
- ``line`` — ``LINE_LENGTH_M`` (30 m) straight along +x, from ``(s, 0)`` to ``(s+30, 0)``: 31 s of
  walking, 34 s in all.

Three more pinned courses, the **unseen** ones (:data:`UNSEEN_COURSES`): what people really walk and
neither the demonstrations (``random``) nor the paper's experiments show. They exist to judge a policy
on paths it never learned from (``followme robustness``), so no demonstration, practice round or
tuning run may use them:

- ``weave`` — walking on while weaving from side to side, as through a crowd or round street
  furniture: curvature ``WEAVE_CURVATURE_PER_M`` (0.45 m⁻¹ at the peak, a 2.2 m radius) varying as
  a cosine of the distance walked with a ``WEAVE_WAVELENGTH_M`` (7 m) wavelength, so the heading
  swings ±29° and the leader sways 1.1 m from side to side; 28 m (four waves) at 1.0 m/s.
- ``stopgo`` — a street with crossings and shop windows: five straight walks of 2–6 m at 0.8–1.3 m/s,
  each from standstill to standstill, with stops of 1–3 s between them and a gentle 20° bend in two.
- ``spiral`` — a tightening curve, as round a roundabout or into a doorway off a path: the curvature
  grows linearly from 1/8 to 1/2 m⁻¹ (radius 8 m to 2 m) over 18 m to the left at 0.9 m/s (a turn
  of 322°), then 5 m straight on.

Plus any path from a CSV file of ``t,x,y`` (:func:`app.sim.path.load_leader_csv`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.sim.path import PATH_SAMPLE_DT_S, LeaderPath, load_leader_csv
from app.sim.seeding import Stream, stream_rng

__all__ = [
    "DEFAULT_START_DISTANCE_M",
    "EIGHT_RADIUS_M",
    "GENERATED_SCENARIOS",
    "LINE_LENGTH_M",
    "RANDOM_DURATION_S",
    "SCENARIOS",
    "SQUARE_CORNER_PAUSE_S",
    "SQUARE_SIDE_M",
    "STAND_END_S",
    "STAND_START_S",
    "UNSEEN_COURSES",
    "WALK_ACCEL_MPS2",
    "WALK_SPEED_MPS",
    "LeaderPath",
    "load_leader_csv",
    "make_leader_path",
]

DEFAULT_START_DISTANCE_M = 2.0
WALK_SPEED_MPS = 1.0
WALK_ACCEL_MPS2 = 1.0
STAND_START_S = 1.0
STAND_END_S = 2.0
EIGHT_RADIUS_M = 3.0
SQUARE_SIDE_M = 8.0
SQUARE_CORNER_PAUSE_S = 1.0
LINE_LENGTH_M = 30.0
RANDOM_DURATION_S = 110.0
WEAVE_WAVELENGTH_M = 7.0
WEAVE_CURVATURE_PER_M = 0.45
WEAVE_WAVES = 4
_CURVE_STEP_M = 0.05
"""Continuously curving courses are walked as arcs this long (curvature constant along each)."""


@dataclass(frozen=True, slots=True)
class _Piece:
    """A stretch of path: straight (``curvature`` 0) or a circular arc (curvature 1/R, positive left)."""

    length: float
    curvature: float = 0.0


class _PathBuilder:
    """Appends samples on the uniform grid: standing (optionally turning in place) and walking pieces."""

    def __init__(self, x: float, y: float, heading: float, dt: float = PATH_SAMPLE_DT_S) -> None:
        self.dt = dt
        self.x = [x]
        self.y = [y]
        self.heading = [heading]
        self.speed = [0.0]

    def stand(self, duration_s: float, turn_rad: float = 0.0) -> None:
        n = round(duration_s / self.dt)
        x, y, h = self.x[-1], self.y[-1], self.heading[-1]
        for k in range(1, n + 1):
            self._append(x, y, h + turn_rad * k / n, 0.0)

    def walk(self, pieces: list[_Piece], speed: float, accel: float) -> None:
        """Walk the pieces from standstill to standstill: trapezoidal speed (triangular if short)."""
        total = sum(p.length for p in pieces)
        t_acc = speed / accel
        d_acc = 0.5 * speed * t_acc
        if total < 2.0 * d_acc:
            speed = math.sqrt(accel * total)
            t_acc = speed / accel
            d_acc = 0.5 * total
        t_end = 2.0 * t_acc + (total - 2.0 * d_acc) / speed
        x0, y0, h0 = self.x[-1], self.y[-1], self.heading[-1]
        starts = []  # (distance at the piece's start, piece, its start pose)
        s = 0.0
        for piece in pieces:
            starts.append((s, piece, x0, y0, h0))
            x0, y0, h0 = _along(piece, piece.length, x0, y0, h0)
            s += piece.length
        j = 0
        for k in range(1, math.ceil(t_end / self.dt - 1e-9) + 1):
            t = min(k * self.dt, t_end)
            if t < t_acc:
                dist, v = 0.5 * accel * t * t, accel * t
            elif t <= t_end - t_acc:
                dist, v = d_acc + speed * (t - t_acc), speed
            else:
                dist, v = total - 0.5 * accel * (t_end - t) ** 2, accel * (t_end - t)
            while j + 1 < len(starts) and dist >= starts[j + 1][0]:
                j += 1
            s0, piece, px, py, ph = starts[j]
            self._append(*_along(piece, min(dist - s0, piece.length), px, py, ph), v)

    def _append(self, x: float, y: float, heading: float, speed: float) -> None:
        self.x.append(x)
        self.y.append(y)
        self.heading.append(math.atan2(math.sin(heading), math.cos(heading)))
        self.speed.append(speed)

    def build(self, name: str) -> LeaderPath:
        return LeaderPath.from_samples(
            name, self.x, self.y, heading=self.heading, speed=self.speed, sample_dt=self.dt
        )


def _along(piece: _Piece, s: float, x: float, y: float, h: float) -> tuple[float, float, float]:
    """The pose ``s`` metres along a piece that starts at pose ``(x, y, h)``."""
    k = piece.curvature
    if k == 0.0:
        return x + s * math.cos(h), y + s * math.sin(h), h
    h1 = h + k * s
    return x + (math.sin(h1) - math.sin(h)) / k, y - (math.cos(h1) - math.cos(h)) / k, h1


def _eight(start: float) -> LeaderPath:
    b = _PathBuilder(start, 0.0, 0.0)
    b.stand(STAND_START_S)
    loop = 2.0 * math.pi * EIGHT_RADIUS_M
    b.walk(
        [_Piece(loop, 1.0 / EIGHT_RADIUS_M), _Piece(loop, -1.0 / EIGHT_RADIUS_M)],
        WALK_SPEED_MPS,
        WALK_ACCEL_MPS2,
    )
    b.stand(STAND_END_S)
    return b.build("eight")


def _square(start: float) -> LeaderPath:
    b = _PathBuilder(start, 0.0, 0.0)
    b.stand(STAND_START_S)
    for corner in range(4):
        b.walk([_Piece(SQUARE_SIDE_M)], WALK_SPEED_MPS, WALK_ACCEL_MPS2)
        if corner < 3:
            b.stand(SQUARE_CORNER_PAUSE_S, math.pi / 2.0)
    b.stand(STAND_END_S)
    return b.build("square")


def _line(start: float) -> LeaderPath:
    b = _PathBuilder(start, 0.0, 0.0)
    b.stand(STAND_START_S)
    b.walk([_Piece(LINE_LENGTH_M)], WALK_SPEED_MPS, WALK_ACCEL_MPS2)
    b.stand(STAND_END_S)
    return b.build("line")


def _curve(length: float, curvature: Callable[[float], float]) -> list[_Piece]:
    """A curve of ``length`` whose curvature is ``curvature(s)`` at ``s`` metres, as short arcs."""
    n = max(1, math.ceil(length / _CURVE_STEP_M))
    step = length / n
    return [_Piece(step, curvature((i + 0.5) * step)) for i in range(n)]


def _weave(start: float) -> LeaderPath:
    b = _PathBuilder(start, 0.0, 0.0)
    b.stand(STAND_START_S)
    wave = 2.0 * math.pi / WEAVE_WAVELENGTH_M
    pieces = _curve(WEAVE_WAVES * WEAVE_WAVELENGTH_M, lambda s: WEAVE_CURVATURE_PER_M * math.cos(wave * s))
    b.walk(pieces, WALK_SPEED_MPS, WALK_ACCEL_MPS2)
    b.stand(STAND_END_S)
    return b.build("weave")


_STOPGO_WALKS: tuple[tuple[float, float, float, float], ...] = (
    # (length m, speed m/s, bend over the walk in degrees, stop after it in s)
    (4.0, 1.0, 0.0, 2.0),
    (2.0, 0.8, 0.0, 1.0),
    (6.0, 1.3, 20.0, 3.0),
    (3.0, 0.9, 0.0, 1.5),
    (5.0, 1.2, -20.0, 0.0),
)


def _stopgo(start: float) -> LeaderPath:
    b = _PathBuilder(start, 0.0, 0.0)
    b.stand(STAND_START_S)
    for length, speed, bend_deg, stop_s in _STOPGO_WALKS:
        b.walk([_Piece(length, math.radians(bend_deg) / length)], speed, WALK_ACCEL_MPS2)
        if stop_s > 0.0:
            b.stand(stop_s)
    b.stand(STAND_END_S)
    return b.build("stopgo")


def _spiral(start: float) -> LeaderPath:
    b = _PathBuilder(start, 0.0, 0.0)
    b.stand(STAND_START_S)
    length, k0, k1 = 18.0, 1.0 / 8.0, 1.0 / 2.0
    pieces = [*_curve(length, lambda s: k0 + (k1 - k0) * s / length), _Piece(5.0)]
    b.walk(pieces, 0.9, WALK_ACCEL_MPS2)
    b.stand(STAND_END_S)
    return b.build("spiral")


@dataclass(frozen=True, slots=True)
class _Style:
    """How a generated walk draws its segments."""

    name: str
    arc_deg: tuple[float, float]
    radius_m: tuple[float, float]
    corners: bool
    """Also stop and turn on the spot (a junction, a doorway) between segments."""


_PAPER_STYLE = _Style("random", (30.0, 120.0), (2.0, 5.0), corners=False)
_WALK_STYLE = _Style("walk", (30.0, 300.0), (1.5, 6.0), corners=True)


def _random(
    rng: np.random.Generator, duration_s: float, start: float, style: _Style = _PAPER_STYLE
) -> LeaderPath:
    """Forward / left / right / stop (/ corner) segments with human-like speed and curvature ramps."""
    dt = PATH_SAMPLE_DT_S
    accel, brake, curvature_rate = 0.8, 1.0, 0.5
    x, y, h, v, k = start, 0.0, 0.0, 0.0, 0.0
    xs, ys, hs, vs = [x], [y], [h], [v]
    n_total = round(duration_s / dt)
    kind = "forward"

    def append() -> None:
        xs.append(x)
        ys.append(y)
        hs.append(math.atan2(math.sin(h), math.cos(h)))
        vs.append(v)

    while len(xs) <= n_total:
        if kind == "corner":  # brake to a stop, then turn on the spot
            while v > 0.0 and len(xs) <= n_total:
                v = max(v - brake * dt, 0.0)
                x += v * math.cos(h) * dt
                y += v * math.sin(h) * dt
                append()
            k = 0.0
            turn = math.radians(rng.uniform(45.0, 135.0)) * (1.0 if rng.random() < 0.5 else -1.0)
            n = round(rng.uniform(1.0, 2.0) / dt)
            for _ in range(n):
                if len(xs) > n_total:
                    break
                h += turn / n
                append()
            v_goal, k_goal, seg_s = 0.0, 0.0, 0.0
        elif kind == "forward":
            v_goal, k_goal, seg_s = rng.uniform(0.5, 1.4), 0.0, rng.uniform(2.0, 6.0)
        elif kind == "stop":
            v_goal, k_goal, seg_s = 0.0, 0.0, rng.uniform(1.0, 3.0)
        else:
            v_goal = rng.uniform(0.5, 1.2)
            radius = rng.uniform(*style.radius_m)
            angle = rng.uniform(math.radians(style.arc_deg[0]), math.radians(style.arc_deg[1]))
            k_goal = (1.0 if kind == "left" else -1.0) / radius
            seg_s = angle * radius / v_goal
        for _ in range(round(seg_s / dt)):
            if len(xs) > n_total:
                break
            v = min(v + accel * dt, v_goal) if v < v_goal else max(v - brake * dt, v_goal)
            step = curvature_rate * dt
            k = min(k + step, k_goal) if k < k_goal else max(k - step, k_goal)
            h += v * k * dt
            x += v * math.cos(h) * dt
            y += v * math.sin(h) * dt
            append()
        u = rng.random()
        standing = kind in ("stop", "corner")
        choices: tuple[str, ...]
        weights: tuple[float, ...]
        if style.corners:
            choices = ("forward", "left", "right", "corner") + (() if standing else ("stop",))
            weights = (0.35, 0.25, 0.25, 0.15) if standing else (0.25, 0.2, 0.2, 0.2, 0.15)
        else:
            choices = ("forward", "left", "right") if standing else ("forward", "left", "right", "stop")
            weights = (0.4, 0.3, 0.3) if standing else (0.3, 0.225, 0.225, 0.25)
        kind = choices[-1]
        for name, cumulative in zip(choices, np.cumsum(weights), strict=True):
            if u < cumulative:
                kind = name
                break
    return LeaderPath.from_samples(style.name, xs, ys, heading=hs, speed=vs, sample_dt=dt)


def _walk(rng: np.random.Generator, duration_s: float, start: float) -> LeaderPath:
    """``random`` widened to what a person walks when asked to show the chair how to follow."""
    return _random(rng, duration_s, start, _WALK_STYLE)


def _corners(rng: np.random.Generator, duration_s: float, start: float) -> LeaderPath:
    """Straight walks of random length and pace, joined by stops that turn in place 45-135° either way.

    Corners like the square's (where a follower finds the leader 40-60° off its heading), on paths
    the square does not draw: for practice rounds that must leave the evaluation's courses unseen.
    """
    b = _PathBuilder(start, 0.0, 0.0)
    b.stand(STAND_START_S)
    while len(b.x) * b.dt < duration_s:
        b.walk([_Piece(rng.uniform(2.0, 7.0))], rng.uniform(0.6, 1.2), WALK_ACCEL_MPS2)
        turn = math.radians(rng.uniform(45.0, 135.0)) * (1.0 if rng.random() < 0.5 else -1.0)
        b.stand(rng.uniform(0.5, 2.0), turn)
    return b.build("corners").with_duration(duration_s)


_PINNED: dict[str, Callable[[float], LeaderPath]] = {
    "eight": _eight,
    "square": _square,
    "line": _line,
    "weave": _weave,
    "stopgo": _stopgo,
    "spiral": _spiral,
}
SCENARIOS: tuple[str, ...] = (
    "corners",
    "eight",
    "line",
    "random",
    "spiral",
    "square",
    "stopgo",
    "walk",
    "weave",
)
"""The built-in scenario names (any other spec must be a path to a ``.csv`` file)."""
GENERATED_SCENARIOS: tuple[str, ...] = ("corners", "random", "walk")
"""Scenarios drawn from the seed, as long as asked; the others are fixed courses."""
UNSEEN_COURSES: tuple[str, ...] = ("weave", "stopgo", "spiral")
"""Courses kept for judging a policy on paths it never learned from: never a demonstration's."""


def make_leader_path(
    spec: str,
    seed: int,
    duration_s: float | None = None,
    *,
    start_distance_m: float = DEFAULT_START_DISTANCE_M,
) -> LeaderPath:
    """The leader path a scenario spec names: one of :data:`SCENARIOS`, or a path to a ``.csv`` file.

    ``seed`` drives ``random`` and ``corners`` (its own stream of the seed, see :mod:`app.sim.seeding`), so a
    ``SimWorld`` with the same seed walks the same path; the pinned scenarios ignore it. ``duration_s``
    cuts a path short or extends it with the leader standing at the end; ``None`` keeps the scenario's
    own length (``RANDOM_DURATION_S`` for ``random``). ``start_distance_m`` places the built-in scenarios'
    start ahead of the chair; a CSV file's coordinates are used as they are.
    """
    if duration_s is not None and not duration_s > 0.0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    key = spec.strip()
    if key.lower().endswith(".csv"):
        path = load_leader_csv(key)
    elif key.lower() in GENERATED_SCENARIOS:
        rng = stream_rng(seed, Stream.SCENARIO)
        make = {"random": _random, "corners": _corners, "walk": _walk}[key.lower()]
        return make(rng, RANDOM_DURATION_S if duration_s is None else duration_s, start_distance_m)
    elif key.lower() in _PINNED:
        path = _PINNED[key.lower()](start_distance_m)
    else:
        names = ", ".join(SCENARIOS)
        raise ValueError(
            f"unknown scenario {spec!r}; expected one of {names}, or a path to a .csv file (t,x,y)"
        )
    return path if duration_s is None else path.with_duration(duration_s)
