"""The demonstration recipe: how a demonstration set is recorded when nobody says otherwise.

One definition, used by ``followme simulate --controller expert`` (its defaults), the experiments
(``followme robustness`` records every demonstration set with it) and the README. It describes what a
person in the field is asked to do too: the live UI offers the same disturbance while recording
(``app/sim/disturbance.py`` in the simulator; the safety layer bounds it on a real chair).

Changing a default here changes what a new user gets, so each value says what it was measured against
(``docs/results.md``, "Robustness over demonstration sets").
"""

from __future__ import annotations

from dataclasses import dataclass, field

from app.sim.disturbance import DisturbanceConfig


@dataclass(frozen=True)
class DemonstrationRecipe:
    """Where, how long and how a synthetic demonstration set is recorded."""

    scenario: str = "random"
    """The leader walks the paper's demonstration drive (forward, turn and stop segments)."""
    duration_s: float = 110.0
    """The paper's demonstration set is 110 s long."""
    disturbance: DisturbanceConfig | None = field(default_factory=DisturbanceConfig)
    """DART-style: the chair executes the command plus a small disturbance, so the demonstrations
    show recoveries. ``None`` records plain demonstrations."""

    def __post_init__(self) -> None:
        if not self.duration_s > 0.0:
            raise ValueError(f"DemonstrationRecipe.duration_s must be positive, got {self.duration_s}")

    @property
    def perturbed(self) -> bool:
        return self.disturbance is not None

    def describe(self) -> str:
        how = "with a DART disturbance" if self.perturbed else "plain"
        return f"{self.duration_s:.0f} s of {self.scenario}, {how}"


DEFAULT_RECIPE = DemonstrationRecipe()
"""What ``followme simulate --controller expert`` records by default and the README recommends."""

__all__ = ["DEFAULT_RECIPE", "DemonstrationRecipe"]
