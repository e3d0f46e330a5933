"""The chair: a unicycle driven by velocity commands through a lagging, rate-limited actuator.

The paper's chair is holonomic, but follow-me drives it as a unicycle: forward speed ``v`` and yaw rate
``omega`` (that is the action space the policies learn). What matters for following is how the base
answers a command: a motor controller and the chair's inertia make the speed approach the command as a
first-order lag (``time_constant_s``, about 0.2 s), and the drive cannot accelerate faster than its
limits (about 1.0 m/s² and 2.5 rad/s²) whatever it is asked. Speeds saturate at the chair's limits
(1.2 m/s forward, the paper's maximum).

Integration is exact for the lag (the exponential of each step) and second order for the pose (the
heading at mid-step), in steps of at most ``max_step_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from recorder.model import Pose2D


@dataclass(frozen=True, slots=True)
class ChairConfig:
    """The base's response to commands. Defaults: a powered wheelchair's drive."""

    time_constant_s: float = 0.2
    """First-order lag of both speed and yaw rate behind their commands."""
    max_accel_mps2: float = 1.0
    """Largest change of forward speed per second, either way."""
    max_yaw_accel_rps2: float = 2.5
    """Largest change of yaw rate per second, either way."""
    max_speed_mps: float = 1.2
    """Forward speed limit (the paper's maximum linear velocity)."""
    max_reverse_mps: float = 0.6
    """Reverse speed limit (a magnitude)."""
    max_yaw_rate_rps: float = 1.5
    """Yaw rate limit (a magnitude)."""
    max_step_s: float = 0.02
    """Longest integration step; a longer advance is split."""

    def __post_init__(self) -> None:
        for name in (
            "max_accel_mps2",
            "max_yaw_accel_rps2",
            "max_speed_mps",
            "max_reverse_mps",
            "max_yaw_rate_rps",
            "max_step_s",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"ChairConfig.{name} must be positive, got {getattr(self, name)}")
        if not self.time_constant_s >= 0.0:
            raise ValueError(f"ChairConfig.time_constant_s must be >= 0, got {self.time_constant_s}")


@dataclass(frozen=True, slots=True)
class ChairState:
    """Pose in the world frame and the actual (not commanded) speeds."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    v: float = 0.0
    omega: float = 0.0

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.yaw)


class Chair:
    """The simulated base. ``command`` sets what it is asked; ``step(dt)`` moves it ``dt`` seconds."""

    __slots__ = (
        "_cmd_omega",
        "_cmd_v",
        "_dv_max",
        "_dw_max",
        "_gain",
        "_step_dt",
        "config",
        "omega",
        "v",
        "x",
        "y",
        "yaw",
    )

    def __init__(self, config: ChairConfig | None = None, start: ChairState | None = None) -> None:
        self.config = config or ChairConfig()
        self._step_dt = -1.0
        self._gain = self._dv_max = self._dw_max = 0.0
        self.reset(start or ChairState())

    def reset(self, state: ChairState) -> None:
        """Put the chair at ``state`` with a zero command."""
        self.x = state.x
        self.y = state.y
        self.yaw = state.yaw
        self.v = state.v
        self.omega = state.omega
        self._cmd_v = 0.0
        self._cmd_omega = 0.0

    @property
    def state(self) -> ChairState:
        return ChairState(self.x, self.y, self.yaw, self.v, self.omega)

    @property
    def commanded(self) -> tuple[float, float]:
        """The command the actuator currently tracks, after saturation."""
        return self._cmd_v, self._cmd_omega

    def command(self, v: float, omega: float) -> None:
        """Ask for ``(v, omega)``; saturated at the speed limits. A non-finite value means stop."""
        cfg = self.config
        if not (math.isfinite(v) and math.isfinite(omega)):
            v = omega = 0.0
        self._cmd_v = min(max(v, -cfg.max_reverse_mps), cfg.max_speed_mps)
        self._cmd_omega = min(max(omega, -cfg.max_yaw_rate_rps), cfg.max_yaw_rate_rps)

    def step(self, dt: float) -> None:
        """Advance ``dt`` seconds under the current command (split into steps of at most ``max_step_s``)."""
        max_step = self.config.max_step_s
        # A tick's dt is a difference of float times: allow rounding before splitting off a sliver.
        while dt > max_step * (1.0 + 1e-9):
            self._step(max_step)
            dt -= max_step
        if dt > 0.0:
            self._step(dt)

    def _step(self, dt: float) -> None:
        if abs(dt - self._step_dt) > 1e-12:
            cfg = self.config
            tau = cfg.time_constant_s
            self._gain = 1.0 - math.exp(-dt / tau) if tau > 0.0 else 1.0
            self._dv_max = cfg.max_accel_mps2 * dt
            self._dw_max = cfg.max_yaw_accel_rps2 * dt
            self._step_dt = dt
        gain = self._gain
        dv_max = self._dv_max
        dw_max = self._dw_max
        v = self.v
        w = self.omega
        dv = (self._cmd_v - v) * gain
        dv = dv_max if dv > dv_max else (-dv_max if dv < -dv_max else dv)
        dw = (self._cmd_omega - w) * gain
        dw = dw_max if dw > dw_max else (-dw_max if dw < -dw_max else dw)
        v_mean = v + 0.5 * dv
        w_mean = w + 0.5 * dw
        self.v = v + dv
        self.omega = w + dw
        yaw = self.yaw
        heading = yaw + 0.5 * w_mean * dt
        self.x += v_mean * math.cos(heading) * dt
        self.y += v_mean * math.sin(heading) * dt
        yaw += w_mean * dt
        if yaw > math.pi:
            yaw -= 2.0 * math.pi
        elif yaw <= -math.pi:
            yaw += 2.0 * math.pi
        self.yaw = yaw
