"""The synthetic demonstrator: a human-like expert that plays the operator in simulated sessions.

It must be imitable. A policy learns to map the radios' observations ``(r1, a1, r2, a2)`` (and, for an
LSTM, their last two seconds) to the operator's command; a demonstrator that reacted to anything the
radios cannot show (the leader's true position or velocity, say) would make demonstrations that no
policy can reproduce from them (``shared/MEASURED.md``: an LSTM then did no better than predicting the
mean). So this one sees **only the noisy observation**, as a policy would, and acts on what it can
estimate from it: the leader's distance and bearing and their rates.

How it drives, and why:

- **Perception** (:class:`app.sim.perception.LeaderTracker`): the two radios fused into one point in
  the chair frame (after subtracting ``range_offset_m``, the typical ranging bias a person would not
  perceive), a radio that reads much longer than its partner left out as NLOS, and the point's distance
  and bearing tracked by alpha-beta filters that also yield their rates.
- **Following**: a person keeps a gap that grows with speed: ``standstill_distance_m`` (1.2 m) when the
  leader stands, ``follow_distance_m`` (1.9 m on the percept; about 1.8 m true on average) behind a
  leader walking at ``reference_speed_mps`` (1 m/s). So ``v = min(k (d − d_stop), v_max) + k_rate ḋ``
  with ``k = v_ref / (d_follow − d_stop)``. The gap term is what makes the demonstrations imitable: in
  steady following the relative observation alone (``d`` with ``ḋ = 0``) says how fast to go, whereas a
  constant gap would leave the speed to something the radios cannot see. The rate term answers a leader
  who speeds up or stops before the gap has changed much; it is added after the gap term saturates, so
  a leader who slows down is answered at once even while the chair is far behind. Forward speed fades
  with ``cos(bearing)`` (no driving ahead while the leader is off to the side) and never goes negative
  except when the leader comes closer than ``reverse_distance_m`` (0.8 m): then it backs off gently, at
  most ``max_reverse_mps``. Steering: ``ω = k_b·bearing + k_br·bearing_rate + k_i·I``, where ``I`` is a
  leaky integral of the bearing (time constant ``bearing_integral_time_s``, 2 s): a person keeps turning
  until the leader is straight ahead. Without it the steering is proportional and a sustained turn
  leaves a steady offset of ``yaw rate / k_b`` (the eight's 1/3 rad/s at ``k_b`` 1.6: 12°); a higher
  proportional gain instead oscillates, the loop's delays (reaction, smoothing, the chair's lag) allow
  no more. The leak keeps the memory short (63 % of it within the LSTM's 2 s window), so what the
  demonstrations show stays learnable from the radios' recent history.
- **Human timing**: the command is smoothed (first order, ``smoothing_s`` 0.05 s), its changes are
  limited (``max_accel_mps2`` 0.5, ``max_decel_mps2`` 0.9, ``max_yaw_accel_rps2``: a person drives
  smoothly, the rider's comfort first), and it reaches the joystick ``reaction_delay_s`` (0.15 s) late
  (a delay line).
- **Lost readings**: with no fresh reading it holds its last intention for ``hold_s``, then slows to a
  stop (at its braking limit); after a long gap its percept restarts from the next reading.

It is stepped once per tick (``tick_period_s``, the loop's 50 Hz) and is deterministic: the same
observations give the same commands. To play the human of a manual session, wrap it in
:class:`app.core.operators.ScriptedOperator`.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field

from app.sim.geometry import RadioMount
from app.sim.perception import LeaderTracker, PerceptionConfig
from recorder.model import STOP, TICK_PERIOD_S, Command, Observation


@dataclass(frozen=True, slots=True)
class DemonstratorConfig:
    """The synthetic operator's perception, following behaviour and timing."""

    tick_period_s: float = TICK_PERIOD_S
    """It is stepped once per tick of the loop."""
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    follow_distance_m: float = 1.9
    """Gap (on the percept) behind a leader walking at ``reference_speed_mps``; ≈ 1.8 m true on average."""
    reference_speed_mps: float = 1.0
    standstill_distance_m: float = 1.2
    """Gap behind a standing leader."""
    distance_rate_gain: float = 0.3
    """m/s of forward speed per m/s of distance rate."""
    bearing_gain_rps: float = 2.0
    bearing_rate_gain: float = 0.4
    bearing_integral_gain: float = 1.05
    """rad/s of yaw rate per rad·s of the leaky integral of the bearing (0: none)."""
    bearing_integral_time_s: float = 2.0
    """Leak time constant of the bearing integral (the last 2 s, an LSTM's window, hold 1 - e^-1 = 63 %)."""
    reverse_distance_m: float = 0.8
    """Closer than this, it backs off."""
    max_reverse_mps: float = 0.3
    max_speed_mps: float = 1.2
    max_yaw_rate_rps: float = 1.0
    max_accel_mps2: float = 0.5
    max_decel_mps2: float = 0.9
    """A person brakes harder than they accelerate (the chair's own limit still applies)."""
    max_yaw_accel_rps2: float = 4.0
    smoothing_s: float = 0.05
    """Time constant of the first-order smoothing of the command."""
    reaction_delay_s: float = 0.15
    """How late the command reaches the joystick (a delay line)."""
    hold_s: float = 0.5
    """How long the last intention is held with no fresh reading, before slowing to a stop."""

    def __post_init__(self) -> None:
        if not self.tick_period_s > 0.0:
            raise ValueError(f"DemonstratorConfig.tick_period_s must be positive, got {self.tick_period_s}")
        if not self.follow_distance_m > self.standstill_distance_m > self.reverse_distance_m >= 0.0:
            raise ValueError(
                "DemonstratorConfig needs follow_distance_m > standstill_distance_m > "
                "reverse_distance_m >= 0, "
                f"got {self.follow_distance_m}, {self.standstill_distance_m}, {self.reverse_distance_m}"
            )
        if self.reaction_delay_s < 0.0 or self.smoothing_s < 0.0:
            raise ValueError("DemonstratorConfig.reaction_delay_s and smoothing_s must be >= 0")


class Demonstrator:
    """A human-like follow-me operator acting on the UWB observation only (a ``Controller``)."""

    def __init__(
        self,
        config: DemonstratorConfig | None = None,
        mounts: tuple[RadioMount, RadioMount] | None = None,
    ) -> None:
        """``mounts``, when given, are the chair's radio mounts (they replace ``config.perception``'s)."""
        cfg = config or DemonstratorConfig()
        if mounts is not None:
            cfg = dataclasses.replace(cfg, perception=dataclasses.replace(cfg.perception, mounts=mounts))
        self.config = cfg
        dt = cfg.tick_period_s
        self._percept = LeaderTracker(cfg.perception, dt)
        self._gain = cfg.reference_speed_mps / (cfg.follow_distance_m - cfg.standstill_distance_m)
        self._smooth = 1.0 - math.exp(-dt / cfg.smoothing_s) if cfg.smoothing_s > 0.0 else 1.0
        self._dv_up = cfg.max_accel_mps2 * dt
        self._dv_down = cfg.max_decel_mps2 * dt
        self._dw = cfg.max_yaw_accel_rps2 * dt
        self._delay_ticks = round(cfg.reaction_delay_s / dt)
        self._line: deque[Command] = deque(maxlen=self._delay_ticks + 1)
        self.reset()

    def reset(self) -> None:
        """Forget everything: no track, zero command, an empty delay line."""
        self._percept.reset()
        self._target_v = 0.0
        self._target_w = 0.0
        self._bearing_integral = 0.0
        self._smooth_v = 0.0
        self._smooth_w = 0.0
        self._v = 0.0
        self._w = 0.0
        self._line.clear()

    def take_over_from(self, v: float, omega: float) -> None:
        """Start driving from the chair's actual motion ``(v, omega)``, as a person who grabs the
        controls of a moving chair does: its smoothed, rate-limited and delayed command continues from
        there, while what it perceived (the track, the bearing integral) is kept."""
        self._smooth_v = self._v = v
        self._smooth_w = self._w = omega
        self._line.clear()
        self._line.extend([Command(v, omega)] * self._delay_ticks)

    @property
    def estimate(self) -> tuple[float, float, float, float] | None:
        """The current percept ``(distance, distance rate, bearing, bearing rate)``, or ``None``."""
        p = self._percept
        if not p.tracking:
            return None
        return p.distance, p.distance_rate, p.bearing, p.bearing_rate

    def step(self, observation: Observation) -> Command:
        """One tick: perceive, decide, smooth, limit, and return the command decided a reaction time ago."""
        cfg = self.config
        percept = self._percept
        if percept.update(observation):
            self._target_v, self._target_w = self._follow()
        elif not percept.tracking or percept.stale_s > cfg.hold_s:
            self._target_v = 0.0
            self._target_w = 0.0
            self._bearing_integral = 0.0
        # else: hold the last intention through a short gap.
        k = self._smooth
        self._smooth_v += (self._target_v - self._smooth_v) * k
        self._smooth_w += (self._target_w - self._smooth_w) * k
        v = self._v
        dv = self._smooth_v - v
        braking = (v > 0.0 and dv < 0.0) or (v < 0.0 and dv > 0.0)
        limit = self._dv_down if braking else self._dv_up
        self._v = v + (limit if dv > limit else (-limit if dv < -limit else dv))
        dw = self._smooth_w - self._w
        self._w += self._dw if dw > self._dw else (-self._dw if dw < -self._dw else dw)
        line = self._line
        line.append(Command(self._v, self._w))
        if len(line) <= self._delay_ticks:
            return STOP
        return line[0]

    def _follow(self) -> tuple[float, float]:
        """The command the percept calls for, before smoothing and limits."""
        cfg = self.config
        p = self._percept
        d = p.distance
        b = p.bearing
        # The gap term saturates before the rate term is added, so that a leader who slows down is
        # answered at once even while the chair is far behind and driving flat out.
        gap = self._gain * (d - cfg.standstill_distance_m)
        forward = (
            gap if gap < cfg.max_speed_mps else cfg.max_speed_mps
        ) + cfg.distance_rate_gain * p.distance_rate
        cos_b = math.cos(b)
        forward = forward * cos_b if forward > 0.0 and cos_b > 0.0 else 0.0
        backward = self._gain * (d - cfg.reverse_distance_m)
        v = forward + backward if backward < 0.0 else forward
        v = (
            cfg.max_speed_mps
            if v > cfg.max_speed_mps
            else (-cfg.max_reverse_mps if v < -cfg.max_reverse_mps else v)
        )
        w_max = cfg.max_yaw_rate_rps
        w = cfg.bearing_gain_rps * b + cfg.bearing_rate_gain * p.bearing_rate
        if cfg.bearing_integral_gain > 0.0:
            dt = cfg.tick_period_s
            integral = self._bearing_integral * (1.0 - dt / cfg.bearing_integral_time_s) + b * dt
            bound = w_max / cfg.bearing_integral_gain
            self._bearing_integral = (
                bound if integral > bound else (-bound if integral < -bound else integral)
            )
            w += cfg.bearing_integral_gain * self._bearing_integral
        return v, w_max if w > w_max else (-w_max if w < -w_max else w)
