"""The hand-tuned baseline: proportional follow-me on the raw UWB readings, as the paper compares against.

It is the controller one writes before learning anything: take the mean of the radios' ranges and the
mean of their angles, as they come (no filtering, no estimation of the leader's motion), and drive

    v = k_d · deadzone(r̄ − d_follow, dz_d)        clipped to [min_speed, max_speed]
    ω = k_a · deadzone(ā, dz_a)                   clipped to ±max_yaw_rate

where ``deadzone(e, dz)`` is 0 inside ``±dz`` and ``e ∓ dz`` outside (continuous, so the command never
jumps at the edge). The dead zones keep it from hunting on noise when the leader stands still.

What it cannot do, by construction, is what makes it the baseline: with no rate term it acts only once
the gap has already changed, so it settles behind a walking leader at ``d_follow + dz + v / k_d`` (it
lags) and brakes late; and every burst of ranging noise or NLOS bias goes straight into the command (it
rides less smoothly). Those are the costs the paper's learned policies remove.

When no radio has a fresh valid range it asks to stop (``STOP``); the loop's safety layer decides how to
ramp down. With ranges but no valid angle it drives on the ranges and does not steer.

The gains live in :class:`BaselineConfig`, loadable from JSON (``BaselineConfig.from_json(path)``), so
that a tuning session changes a file, not the code.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from recorder.model import STOP, Command, Observation


@dataclass(frozen=True, slots=True)
class BaselineConfig:
    """The baseline's gains and limits."""

    follow_distance_m: float = 1.8
    """The mean range it holds (raw: the radios' bias included)."""
    distance_gain: float = 1.5
    """m/s of forward speed per metre of range error beyond the dead zone."""
    distance_dead_zone_m: float = 0.1
    angle_gain: float = 1.5
    """rad/s of yaw rate per radian of mean angle beyond the dead zone."""
    angle_dead_zone_rad: float = 0.05
    max_speed_mps: float = 1.2
    min_speed_mps: float = 0.0
    """Lowest forward speed; 0 means it never reverses."""
    max_yaw_rate_rps: float = 1.0
    max_reading_age_s: float = 0.1
    """Readings older than this count as missing."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"BaselineConfig.{f.name} must be a finite number, got {value!r}")
        if self.min_speed_mps > self.max_speed_mps:
            raise ValueError(
                f"BaselineConfig.min_speed_mps ({self.min_speed_mps}) exceeds "
                f"max_speed_mps ({self.max_speed_mps})"
            )
        for name in ("distance_dead_zone_m", "angle_dead_zone_rad", "max_yaw_rate_rps", "max_reading_age_s"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"BaselineConfig.{name} must be >= 0, got {getattr(self, name)}")

    def to_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> BaselineConfig:
        """A config from a mapping of field names to numbers; missing fields keep their defaults."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"unknown BaselineConfig field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        return cls(**values)

    def to_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")

    @classmethod
    def from_json(cls, path: str | Path) -> BaselineConfig:
        file = Path(path)
        try:
            values = json.loads(file.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{file}: not valid JSON: {exc}") from None
        if not isinstance(values, dict):
            raise ValueError(f"{file}: expected a JSON object of BaselineConfig fields")
        try:
            return cls.from_dict(values)
        except ValueError as exc:
            raise ValueError(f"{file}: {exc}") from None


def _dead_zone(error: float, width: float) -> float:
    if error > width:
        return error - width
    if error < -width:
        return error + width
    return 0.0


class BaselineController:
    """Proportional follow-me on the mean raw range and angle (a ``Controller``; stateless)."""

    def __init__(self, config: BaselineConfig | None = None) -> None:
        self.config = config or BaselineConfig()

    def reset(self) -> None:
        """Nothing to forget: the baseline keeps no state."""

    def step(self, observation: Observation) -> Command:
        cfg = self.config
        max_age = cfg.max_reading_age_s
        range_sum = 0.0
        angle_sum = 0.0
        ranges = 0
        angles = 0
        for reading in observation.radios:
            if reading.range_valid and reading.age_s <= max_age:
                range_sum += reading.range_m
                ranges += 1
                if reading.aoa_valid:
                    angle_sum += reading.aoa_rad
                    angles += 1
        if ranges == 0:
            return STOP
        v = cfg.distance_gain * _dead_zone(
            range_sum / ranges - cfg.follow_distance_m, cfg.distance_dead_zone_m
        )
        v = min(max(v, cfg.min_speed_mps), cfg.max_speed_mps)
        if angles == 0:
            return Command(v, 0.0)
        w = cfg.angle_gain * _dead_zone(angle_sum / angles, cfg.angle_dead_zone_rad)
        return Command(v, min(max(w, -cfg.max_yaw_rate_rps), cfg.max_yaw_rate_rps))
