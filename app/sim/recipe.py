"""The recipe: how a demonstration set is recorded and practised when nobody says otherwise.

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
from trainer.weighting import WeightingName, check_weighting


@dataclass(frozen=True)
class PracticeRound:
    """One round of the product's own loop after the first training: the policy drives, the operator
    takes over whenever it errs, and the policy is retrained on demonstration + round.

    In the field this is the Retrain panel's flow (shadow, "Promote to drive", autonomous with the
    deadman held, takeovers recorded as interventions, Retrain with Sirius). In the simulator the
    simulated operator (``app.sim.takeover``) takes over. The round drives paths of its own
    (``corners``: straight walks joined by turns on the spot), never an evaluation course.
    """

    scenario: str = "corners"
    duration_s: float = 120.0
    """Two minutes of driving: on the tuning sets about a third of it is corrections."""
    weighting: WeightingName = "sirius"
    """How the retrain weights the round (``trainer.weighting``): Sirius gave the three experiments'
    best figures after one round in ``followme dagger`` (docs/results.md)."""
    seed_offset: int = 500
    """The round's path is drawn from the set's seed plus this: a path no demonstration walked."""

    def __post_init__(self) -> None:
        if not self.duration_s > 0.0:
            raise ValueError(f"PracticeRound.duration_s must be positive, got {self.duration_s}")
        check_weighting(self.weighting)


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
    practice: PracticeRound | None = field(default_factory=PracticeRound)
    """After the first training, one practice round with takeovers and a retrain; ``None``: none."""

    def __post_init__(self) -> None:
        if not self.duration_s > 0.0:
            raise ValueError(f"DemonstrationRecipe.duration_s must be positive, got {self.duration_s}")

    @property
    def perturbed(self) -> bool:
        return self.disturbance is not None

    def describe(self) -> str:
        how = "with a DART disturbance" if self.perturbed else "plain"
        text = f"{self.duration_s:.0f} s of {self.scenario}, {how}"
        if self.practice is not None:
            p = self.practice
            text += (
                f", then a {p.duration_s:.0f} s practice round on {p.scenario} with takeovers ({p.weighting})"
            )
        return text


DEFAULT_RECIPE = DemonstrationRecipe()
"""What ``followme simulate --controller expert`` records by default and the README recommends."""

__all__ = ["DEFAULT_RECIPE", "DemonstrationRecipe", "PracticeRound"]
