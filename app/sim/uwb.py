"""The UWB sensor model: one radio on the chair measuring range and angle of arrival to the leader's tag.

Range (two-way ranging)::

    range = true distance + device bias + N(0, σ_device) + NLOS extra        (rounded to 1 mm)

- The **device bias** is constant per radio (antenna delay miscalibration), drawn per seed uniform in
  ``bias_m`` (+0.2..+0.5 m). It dominates the real error: on the TIERS data set
  (``shared/fixtures/tiers-uwb-mrs/uwb_vs_mocap_ranges.csv``, 6 node pairs, 8,712 ranges against motion
  capture) the per-pair mean error runs from +0.19 to +0.53 m while the per-pair std is 0.05–0.16 m.
- The **noise std** is per radio too, drawn uniform in ``noise_std_m`` (0.05..0.09 m); non-line-of-sight
  bursts add the rest of the spread, so that a device's total std lands in the measured 0.05–0.16 m
  (``tests/test_sim_uwb.py`` checks both figures against the CSV).
- **Non-line-of-sight** (a body or an obstacle between tag and radio) is a two-state process in
  continuous time: out of a burst, the next one starts after an exponential wait at ``nlos_rate_hz``
  (memoryless, 0.025/s); a burst lasts ``nlos_duration_s`` (0.2..1.0 s, uniform). During one the range
  reads long by a constant drawn in ``nlos_extra_m`` (0.2..0.8 m) and the angle is
  ``nlos_aoa_noise_factor`` times noisier (multipath). Bounded bursts rather than exponential ones keep
  a rare 3 s burst from dominating a device's statistics. About 1.5 % of the time is NLOS.
- **Dropouts**: a reading is lost independently with ``dropout_probability`` (1 %), and in **outages**
  (the same kind of process: ``outage_rate_hz`` 0.02/s, ``outage_duration_s`` 0.1..0.5 s) every reading
  is lost. A lost reading is invalid: NaN with both flags ``False``.

Angle of arrival (phase difference between two antennas)::

    aoa = true bearing in the radio frame + device offset + N(0, σ_aoa / cos θ)   (rounded to 0.01°)

A two-antenna array measures the phase difference, proportional to ``sin θ``: it cannot tell a tag in
front at θ from one behind at π−θ, and its resolution degrades as ``1/cos θ`` towards ±90° (capped at
3.3×). A tag behind the radio (|θ| > 90°) either shows at its mirror image π−θ
(``outside_fov="mirror"``, the default: what the hardware does) or keeps its true bearing
(``"invalid"``: a driver that knows the array's limits); then, in both modes, an angle past ``fov_rad``
(±65°) is invalid while the range stays valid. So with ``"mirror"`` a tag behind the chair can show as
a valid angle in front, and with ``"invalid"`` it has none.

Each radio reports at ``rate_hz`` (50 Hz) with its own phase, drawn per seed. Every draw happens per
sample in a fixed order whatever the geometry (noise for an invalid angle is drawn and discarded), and
the NLOS and outage processes run on time: with one seed, two controllers compared in the same
scenario meet the same noise, bursts and dropouts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from app.sim.geometry import DEFAULT_MOUNTS, RadioMount
from app.sim.seeding import Draws
from recorder.model import INVALID_READING, UwbReading

__all__ = ["DEFAULT_MOUNTS", "SENSOR_PROFILES", "RadioMount", "UwbRadio", "UwbSensorConfig"]

OutsideFov = Literal["invalid", "mirror"]

_HALF_PI = 0.5 * math.pi
_TWO_PI = 2.0 * math.pi
_MIN_COS = 0.3  # caps the 1/cos θ growth of the angle noise at about 3.3x, near the edge of the view


@dataclass(frozen=True, slots=True)
class UwbSensorConfig:
    """One radio's error model. The defaults are calibrated on the real TIERS ranging data."""

    rate_hz: float = 50.0
    bias_m: tuple[float, float] = (0.2, 0.5)
    """Range of the per-device constant range bias, drawn uniform per seed."""
    noise_std_m: tuple[float, float] = (0.05, 0.09)
    """Range of the per-device Gaussian range noise std, drawn uniform per seed."""
    nlos_rate_hz: float = 0.025
    """Rate at which NLOS bursts start (per second of line of sight)."""
    nlos_duration_s: tuple[float, float] = (0.2, 1.0)
    """Range of one NLOS burst's length, drawn uniform per burst."""
    nlos_extra_m: tuple[float, float] = (0.2, 0.8)
    """Range of the extra (positive) range bias of one NLOS burst, drawn uniform per burst."""
    nlos_aoa_noise_factor: float = 3.0
    dropout_probability: float = 0.01
    outage_rate_hz: float = 0.02
    """Rate at which outages (every reading lost) start."""
    outage_duration_s: tuple[float, float] = (0.1, 0.5)
    """Range of one outage's length, drawn uniform per outage."""
    aoa_noise_std_rad: float = math.radians(3.0)
    """Angle noise std at boresight; it grows as 1/cos θ off axis."""
    aoa_offset_std_rad: float = math.radians(1.0)
    """Std of the per-device constant angle offset (array calibration)."""
    fov_rad: float = math.radians(65.0)
    outside_fov: OutsideFov = "mirror"
    max_range_m: float = 40.0
    range_resolution_m: float = 0.001
    aoa_resolution_rad: float = math.radians(0.01)
    random_phase: bool = True
    """Draw each radio's sampling phase within a period; ``False``: samples at ``k / rate_hz``."""

    def __post_init__(self) -> None:
        if not self.rate_hz > 0.0:
            raise ValueError(f"UwbSensorConfig.rate_hz must be positive, got {self.rate_hz}")
        if self.outside_fov not in ("invalid", "mirror"):
            raise ValueError(
                f"UwbSensorConfig.outside_fov must be 'invalid' or 'mirror', got {self.outside_fov!r}"
            )
        if not 0.0 <= self.dropout_probability < 1.0:
            raise ValueError(
                f"UwbSensorConfig.dropout_probability must be in [0, 1), got {self.dropout_probability}"
            )
        for name in ("bias_m", "noise_std_m", "nlos_extra_m", "nlos_duration_s", "outage_duration_s"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"UwbSensorConfig.{name} must be (low, high), got {(lo, hi)}")

    @classmethod
    def ideal(cls) -> UwbSensorConfig:
        """A perfect radio: no bias, noise, NLOS, dropouts or quantization; samples on the tick grid.

        The field of view stays (it is geometry, not error).
        """
        return cls(
            bias_m=(0.0, 0.0),
            noise_std_m=(0.0, 0.0),
            nlos_rate_hz=0.0,
            dropout_probability=0.0,
            outage_rate_hz=0.0,
            aoa_noise_std_rad=0.0,
            aoa_offset_std_rad=0.0,
            range_resolution_m=0.0,
            aoa_resolution_rad=0.0,
            random_phase=False,
        )

    @classmethod
    def profile(cls, name: str) -> UwbSensorConfig:
        """A named error model: ``nominal`` (the calibrated defaults) or a harsher one for robustness runs.

        ``noisy``: twice the range and angle noise. ``nlos``: NLOS bursts eight times as often and twice
        as long (a crowd between leader and chair). ``dropouts``: 10 % of readings lost and outages five
        times as often, up to 1 s. ``harsh``: all three at once.
        """
        nominal = cls()
        noisy = {
            "noise_std_m": (2 * nominal.noise_std_m[0], 2 * nominal.noise_std_m[1]),
            "aoa_noise_std_rad": 2 * nominal.aoa_noise_std_rad,
        }
        nlos = {
            "nlos_rate_hz": 8 * nominal.nlos_rate_hz,
            "nlos_duration_s": (2 * nominal.nlos_duration_s[0], 2 * nominal.nlos_duration_s[1]),
        }
        dropouts = {
            "dropout_probability": 0.10,
            "outage_rate_hz": 5 * nominal.outage_rate_hz,
            "outage_duration_s": (nominal.outage_duration_s[0], 1.0),
        }
        profiles: dict[str, dict[str, object]] = {
            "nominal": {},
            "noisy": noisy,
            "nlos": nlos,
            "dropouts": dropouts,
            "harsh": {**noisy, **nlos, **dropouts},
        }
        if name not in profiles:
            raise ValueError(f"unknown sensor profile {name!r}; expected one of {', '.join(SENSOR_PROFILES)}")
        return dataclasses.replace(nominal, **profiles[name])  # type: ignore[arg-type]


SENSOR_PROFILES = ("nominal", "noisy", "nlos", "dropouts", "harsh")
"""Names :meth:`UwbSensorConfig.profile` knows."""


def _device_constants(config: UwbSensorConfig, draws: Draws) -> tuple[float, float, float]:
    """One device's range bias, range noise std and angle offset, in that order of draws."""
    lo, hi = config.bias_m
    bias = lo + (hi - lo) * draws.uniform()
    lo, hi = config.noise_std_m
    noise = lo + (hi - lo) * draws.uniform()
    return bias, noise, config.aoa_offset_std_rad * draws.normal()


def _exponential(draws: Draws, rate_hz: float) -> float:
    """An exponential waiting time (s) at ``rate_hz``; infinite when the rate is zero."""
    if rate_hz <= 0.0:
        return math.inf
    return -math.log(1.0 - draws.uniform()) / rate_hz


class UwbRadio:
    """One radio: samples the tag at its own 50 Hz schedule and keeps its latest reading.

    The world calls :meth:`measure` at each of the radio's sample times (``next_sample_s``) with the tag's
    position in the chair frame; :meth:`reading` gives what the loop sees at a later time.
    """

    __slots__ = (
        "_aoa",
        "_aoa_inv",
        "_aoa_std",
        "_aoa_step",
        "_aoa_valid",
        "_draws",
        "_fov",
        "_index",
        "_last_valid_s",
        "_max_range",
        "_mirror",
        "_next_drop",
        "_next_event_s",
        "_nlos",
        "_nlos_aoa_factor",
        "_nlos_extra",
        "_nlos_toggle_s",
        "_outage",
        "_outage_toggle_s",
        "_range",
        "_range_inv",
        "_range_step",
        "_range_valid",
        "_sample_s",
        "aoa_offset_rad",
        "bias_m",
        "config",
        "mount",
        "next_sample_s",
        "noise_std_m",
        "period_s",
        "phase_s",
    )

    def __init__(
        self,
        mount: RadioMount,
        config: UwbSensorConfig,
        rng: np.random.Generator,
        device_rng: np.random.Generator | None = None,
    ) -> None:
        """``device_rng``, when given, draws the per-device constants (bias, noise level, angle offset)
        instead of ``rng``: the same physical radio under different runs. ``rng`` still makes the same
        draws either way, so the run's noise does not depend on where the constants came from."""
        self.mount = mount
        self.config = config
        draws = Draws(rng)
        self._draws = draws
        # Per-device constants, drawn first and always in this order.
        self.bias_m, self.noise_std_m, self.aoa_offset_rad = _device_constants(config, draws)
        if device_rng is not None:
            self.bias_m, self.noise_std_m, self.aoa_offset_rad = _device_constants(config, Draws(device_rng))
        self.period_s = 1.0 / config.rate_hz
        phase_u = draws.uniform()
        # In (0, period]: the first reading arrives after the start, never exactly at it.
        self.phase_s = self.period_s * (1.0 - phase_u) if config.random_phase else self.period_s
        self._fov = config.fov_rad
        self._mirror = config.outside_fov == "mirror"
        self._index = 0
        self.next_sample_s = self.phase_s
        self._nlos = False
        self._nlos_extra = 0.0
        self._nlos_toggle_s = _exponential(draws, config.nlos_rate_hz)
        self._outage = False
        self._outage_toggle_s = _exponential(draws, config.outage_rate_hz)
        self._next_drop = self._drop_gap()
        self._sample_s = -math.inf
        self._last_valid_s = -math.inf
        self._next_event_s = min(self._nlos_toggle_s, self._outage_toggle_s)
        self._max_range = config.max_range_m
        self._aoa_std = config.aoa_noise_std_rad
        self._nlos_aoa_factor = config.nlos_aoa_noise_factor
        self._range_step = config.range_resolution_m
        self._range_inv = 1.0 / self._range_step if self._range_step > 0.0 else 0.0
        self._aoa_step = config.aoa_resolution_rad
        self._aoa_inv = 1.0 / self._aoa_step if self._aoa_step > 0.0 else 0.0
        self._range = math.nan
        self._aoa = math.nan
        self._range_valid = False
        self._aoa_valid = False

    @property
    def in_nlos(self) -> bool:
        """Whether the latest sample fell in an NLOS burst (for tests and plots, not for controllers)."""
        return self._nlos

    def _drop_gap(self) -> int:
        """Samples until the next independent dropout (geometric), so no draw is needed per sample."""
        p = self.config.dropout_probability
        if p <= 0.0:
            return 1 << 62
        return int(math.log(1.0 - self._draws.uniform()) / math.log(1.0 - p))

    def _run_processes(self, t: float) -> None:
        """Advance the NLOS and outage Markov processes to ``t`` (only called when one of them toggles)."""
        cfg = self.config
        draws = self._draws
        while t >= self._nlos_toggle_s:
            self._nlos = not self._nlos
            if self._nlos:
                lo, hi = cfg.nlos_extra_m
                self._nlos_extra = lo + (hi - lo) * draws.uniform()
                lo, hi = cfg.nlos_duration_s
                self._nlos_toggle_s += lo + (hi - lo) * draws.uniform()
            else:
                self._nlos_toggle_s += _exponential(draws, cfg.nlos_rate_hz)
        while t >= self._outage_toggle_s:
            self._outage = not self._outage
            if self._outage:
                lo, hi = cfg.outage_duration_s
                self._outage_toggle_s += lo + (hi - lo) * draws.uniform()
            else:
                self._outage_toggle_s += _exponential(draws, cfg.outage_rate_hz)
        self._next_event_s = min(self._nlos_toggle_s, self._outage_toggle_s)

    def measure(self, t: float, px: float, py: float) -> None:
        """Take the sample due at ``t`` of a tag at ``(px, py)`` in the chair frame."""
        if t >= self._next_event_s:
            self._run_processes(t)
        draws = self._draws
        range_noise = draws.normal()
        aoa_noise = draws.normal()
        if self._next_drop:
            self._next_drop -= 1
            dropped = self._outage
        else:
            dropped = True
            self._next_drop = self._drop_gap()
        self._sample_s = t
        self._index += 1
        self.next_sample_s = self.phase_s + self._index * self.period_s
        mount = self.mount
        dx = px - mount.x
        dy = py - mount.y
        distance = math.hypot(dx, dy)
        if dropped or distance > self._max_range:
            self._range_valid = self._aoa_valid = False
            self._range = self._aoa = math.nan
            return
        r = distance + self.bias_m + self.noise_std_m * range_noise
        if self._nlos:
            r += self._nlos_extra
        if self._range_step:
            r = round(r * self._range_inv) * self._range_step
        self._range = r if r > 0.0 else 0.0
        self._range_valid = True
        self._last_valid_s = t
        theta = math.atan2(dy, dx) - mount.yaw
        if theta > math.pi:
            theta -= _TWO_PI
        elif theta <= -math.pi:
            theta += _TWO_PI
        if self._mirror and (theta > _HALF_PI or theta < -_HALF_PI):
            theta = (math.pi if theta > 0.0 else -math.pi) - theta
        cos_theta = math.cos(theta)
        std = self._aoa_std / (cos_theta if cos_theta > _MIN_COS else _MIN_COS)
        if self._nlos:
            std *= self._nlos_aoa_factor
        a = theta + self.aoa_offset_rad + std * aoa_noise
        if a > math.pi:
            a -= _TWO_PI
        elif a <= -math.pi:
            a += _TWO_PI
        if a > self._fov or a < -self._fov:
            self._aoa_valid = False
            self._aoa = math.nan
            return
        if self._aoa_step:
            a = round(a * self._aoa_inv) * self._aoa_step
        self._aoa = a
        self._aoa_valid = True

    def reading(self, now_s: float) -> UwbReading:
        """What the loop sees at ``now_s``: the latest sample with its age, or an invalid one.

        A lost sample is invalid (NaN, flags ``False``) with the age of the last reading that did arrive
        (infinite when none has), so a consumer sees both that it is missing and for how long.
        """
        if self._range_valid:
            return UwbReading(
                self._range,
                self._aoa,
                True,
                self._aoa_valid,
                now_s - self._sample_s,
                round(self._sample_s * 1e9),
            )
        if self._last_valid_s == -math.inf:
            return INVALID_READING
        return UwbReading(
            math.nan, math.nan, False, False, now_s - self._last_valid_s, round(self._last_valid_s * 1e9)
        )
