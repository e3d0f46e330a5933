"""The simulated world: a leader walking a path, the chair following it, two radios between them.

:class:`SimWorld` owns the clock of the simulation. ``advance_to(t)`` moves everything to time ``t``: the
leader along its path, the chair under its last command (in steps of at most ``ChairConfig.max_step_s``),
and each radio takes every sample due on the way, at its own 50 Hz schedule, with the chair's pose
interpolated within the step and the leader's taken at the sample's exact time. ``observe(t)`` is what
the loop reads: each radio's latest reading and its age.

The loop adapters at the bottom plug a world into ``app.core.ports``: :class:`SimUwbSource` (the radios),
:class:`SimBase` (the actuator); the world itself is the ``GroundTruthSource``. The loop's clock decides
the times; the world only refuses to go backwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from app.sim.chair import Chair, ChairConfig, ChairState
from app.sim.geometry import DEFAULT_MOUNTS, RadioMount
from app.sim.path import LeaderPath
from app.sim.scenarios import DEFAULT_START_DISTANCE_M, make_leader_path
from app.sim.seeding import Stream, stream_rng
from app.sim.uwb import UwbRadio, UwbSensorConfig
from recorder.model import Command, GroundTruth, Observation, Pose2D

_TIME_TOLERANCE_S = 1e-9


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Everything that defines a simulated session; with the seed, it reproduces it exactly."""

    scenario: str = "random"
    """A scenario name (``random``, ``eight``, ``square``, ``line``) or a path to a ``t,x,y`` CSV file."""
    seed: int = 0
    duration_s: float | None = None
    """Length of the leader's path; ``None``: the scenario's own."""
    leader_start_distance_m: float = DEFAULT_START_DISTANCE_M
    """How far ahead of the chair the built-in scenarios start (a CSV path is used as it is)."""
    radios: tuple[RadioMount, RadioMount] = DEFAULT_MOUNTS
    """Where radio 1 (``r1, a1``) and radio 2 (``r2, a2``) sit on the chair."""
    sensor: UwbSensorConfig = field(default_factory=UwbSensorConfig)
    chair: ChairConfig = field(default_factory=ChairConfig)
    hardware_seed: int | None = None
    """Draws the radios' per-device constants (bias, noise level, angle offset) from this seed instead of
    ``seed``: the same chair and radios over runs of different seeds. ``None``: each seed its own radios.
    ``hardware_seed == seed`` is the same world as ``None``."""


class SimWorld:
    """Leader, chair and radios on one simulated clock that starts at 0 and never runs backwards."""

    __slots__ = ("_chair", "_obs", "_obs_t", "_path", "_radios", "_t", "config")

    def __init__(self, config: SimConfig | None = None, leader_path: LeaderPath | None = None) -> None:
        """Build the world of ``config``; ``leader_path`` replaces the scenario's path when given."""
        self.config = config or SimConfig()
        cfg = self.config
        self._path = leader_path or make_leader_path(
            cfg.scenario, cfg.seed, cfg.duration_s, start_distance_m=cfg.leader_start_distance_m
        )
        self._chair = Chair(cfg.chair)
        hardware = cfg.hardware_seed

        def radio(mount: RadioMount, stream: Stream) -> UwbRadio:
            device = stream_rng(hardware, stream) if hardware is not None else None
            return UwbRadio(mount, cfg.sensor, stream_rng(cfg.seed, stream), device)

        self._radios = (radio(cfg.radios[0], Stream.RADIO_1), radio(cfg.radios[1], Stream.RADIO_2))
        self._t = 0.0
        self._obs_t = math.nan
        self._obs = Observation()

    @property
    def leader_path(self) -> LeaderPath:
        return self._path

    @property
    def time_s(self) -> float:
        """The simulation time the world has been advanced to."""
        return self._t

    @property
    def chair(self) -> ChairState:
        """The chair's true pose and speeds now."""
        return self._chair.state

    @property
    def radios(self) -> tuple[UwbRadio, UwbRadio]:
        """The two sensor models (their drawn biases and noise levels, for tests and docs)."""
        return self._radios

    @property
    def done(self) -> bool:
        """Whether the leader's path has ended (the leader stands still from then on)."""
        return self._t >= self._path.duration_s

    def advance_to(self, t: float) -> None:
        """Move the world to time ``t``. The same ``t`` again does nothing; an earlier one is an error."""
        t0 = self._t
        if t <= t0:
            if t < t0 - _TIME_TOLERANCE_S:
                raise ValueError(f"simulation time cannot go backwards: at {t0:.6f} s, asked for {t:.6f} s")
            return
        chair = self._chair
        position = self._path.position
        radio_a, radio_b = self._radios
        max_step = chair.config.max_step_s
        while t0 < t:
            t1 = t if t - t0 <= max_step + _TIME_TOLERANCE_S else t0 + max_step
            x0, y0, yaw0 = chair.x, chair.y, chair.yaw
            chair.step(t1 - t0)
            span = t1 - t0
            dx = chair.x - x0
            dy = chair.y - y0
            dyaw = chair.yaw - yaw0
            if dyaw > math.pi:
                dyaw -= 2.0 * math.pi
            elif dyaw < -math.pi:
                dyaw += 2.0 * math.pi
            for radio in (radio_a, radio_b):
                ts = radio.next_sample_s
                while ts <= t1:
                    f = (ts - t0) / span
                    yaw = yaw0 + f * dyaw
                    c = math.cos(yaw)
                    s = math.sin(yaw)
                    lx, ly = position(ts)
                    ex = lx - (x0 + f * dx)
                    ey = ly - (y0 + f * dy)
                    radio.measure(ts, c * ex + s * ey, c * ey - s * ex)
                    ts = radio.next_sample_s
            t0 = t1
        self._t = t

    def observe(self, t: float) -> Observation:
        """Each radio's latest reading at ``t`` with its age (advancing the world to ``t`` first)."""
        if t == self._obs_t:
            return self._obs
        self.advance_to(t)
        radio_a, radio_b = self._radios
        self._obs = Observation((radio_a.reading(t), radio_b.reading(t)), round(t * 1e9))
        self._obs_t = t
        return self._obs

    def command(self, command: Command) -> None:
        """Set the actuator's input from now on (non-finite values stop the chair)."""
        self._chair.command(command.v, command.omega)

    def ground_truth(self) -> GroundTruth:
        """Where the leader and the chair really are now (``GroundTruthSource``)."""
        x, y = self._path.position(self._t)
        chair = self._chair
        return GroundTruth(
            leader=Pose2D(x, y, self._path.heading(self._t)), chair=Pose2D(chair.x, chair.y, chair.yaw)
        )

    def leader_distance(self) -> float:
        """True distance from the chair's origin (axle centre) to the tag now: the following distance."""
        x, y = self._path.position(self._t)
        return math.hypot(x - self._chair.x, y - self._chair.y)


class SimUwbSource:
    """The radios of a :class:`SimWorld` as the loop's ``UwbSource``."""

    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def read(self, now_s: float) -> Observation:
        self.world.advance_to(now_s)
        return self.world.observe(now_s)

    def close(self) -> None:
        """Nothing to release."""


class SimBase:
    """The chair of a :class:`SimWorld` as the loop's ``Base``.

    ``apply`` first brings the world to ``now_s``, so the previous command acts until then and the new one
    from then on, whatever order the loop calls its ports in.
    """

    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def apply(self, command: Command, now_s: float) -> None:
        self.world.advance_to(now_s)
        self.world.command(command)

    def close(self) -> None:
        """Nothing to release."""
