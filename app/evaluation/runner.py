"""Closed-loop runs in the simulator: one controller, one scenario, several seeds (``followme evaluate``).

Each run is a real session: the simulated world, the 50 Hz loop on a simulated clock, the safety layer
and the recorder, exactly as ``followme simulate`` wires them, so every run can be opened in the review
and re-measured. The controller is one of

- ``baseline``: the hand-tuned controller (``baseline`` mode);
- ``expert``: the synthetic demonstrator driving as the operator (``manual`` mode): the bound imitation
  can reach, since a policy learns from it and sees what it sees;
- a checkpoint directory: the learned policy driving (``autonomous`` mode, nobody to take over).

The runs' figures come from :mod:`app.evaluation.metrics`. The distance error is measured against a
target distance that is measured the way the run is (ground truth in the simulator): a policy's
``mean_true_following_distance_m``; the baseline's configured ``follow_distance_m``; the demonstrator's
``follow_distance_m``; or the caller's ``target_distance_m``, which ``followme table2`` sets to the
demonstrations' distance for every row so that all of them are judged against the same target.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from app.controllers.baseline import BaselineConfig
from app.evaluation.metrics import RunMetrics, RunSeries, aggregate, run_metrics, run_series
from app.sim.demonstrator import DemonstratorConfig
from app.sim.uwb import UwbSensorConfig
from app.sim.world import SimConfig
from app.simulate import SimulateConfig, run_simulation
from recorder.reader import read_session

BUILTIN_CONTROLLERS = ("baseline", "expert")


@dataclass(frozen=True)
class EvaluateConfig:
    """One ``followme evaluate``: a controller on a scenario over seeds, recorded under ``out``."""

    controller: str
    """``baseline``, ``expert`` or a checkpoint directory."""
    scenario: str
    out: Path
    seeds: tuple[int, ...] = (0, 1, 2)
    duration_s: float | None = None
    """Run length; ``None``: the scenario's own (the paper's experiments end when the leader stops)."""
    sensor: str = "nominal"
    """A :meth:`UwbSensorConfig.profile` name: the radios' error model."""
    hardware_seed: int | None = None
    """The same radios (bias, noise level, angle offset) in every run, those of this seed; ``None``:
    each seed draws its own radios (a policy then meets radios other than those it learned on)."""
    target_distance_m: float | None = None
    """Overrides the controller's own target distance."""
    label: str = ""
    """Names the runs' files (default: the controller's name or the checkpoint directory's)."""
    figures: bool = True
    overwrite: bool = False
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    demonstrator: DemonstratorConfig = field(default_factory=DemonstratorConfig)

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ValueError("at least one seed is needed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds repeat: {list(self.seeds)}")
        if self.target_distance_m is not None and not (
            math.isfinite(self.target_distance_m) and self.target_distance_m > 0
        ):
            raise ValueError(f"target distance must be a positive number, got {self.target_distance_m}")
        UwbSensorConfig.profile(self.sensor)  # raises for an unknown name

    @property
    def name(self) -> str:
        if self.label:
            return self.label
        if self.controller in BUILTIN_CONTROLLERS:
            return self.controller
        return Path(self.controller).name or "policy"


@dataclass(frozen=True, eq=False)
class RunRecord:
    seed: int
    session: Path
    metrics: RunMetrics
    series: RunSeries
    figure: Path | None = None


@dataclass(frozen=True, eq=False)
class EvaluationResult:
    config: EvaluateConfig
    target_distance_m: float
    target_source: str
    """Where the target distance came from (``checkpoint``, ``baseline config``, ...)."""
    runs: list[RunRecord]

    @property
    def mean(self) -> dict[str, Any]:
        return aggregate([r.metrics for r in self.runs])

    def as_dict(self) -> dict[str, Any]:
        cfg = self.config
        return {
            "controller": cfg.controller,
            "label": cfg.name,
            "scenario": cfg.scenario,
            "sensor": cfg.sensor,
            "hardware_seed": cfg.hardware_seed,
            "target_distance_m": self.target_distance_m,
            "target_source": self.target_source,
            "seeds": [
                {
                    "seed": r.seed,
                    "session": str(r.session),
                    "figure": str(r.figure) if r.figure else None,
                    **r.metrics.as_dict(),
                }
                for r in self.runs
            ],
            "mean": self.mean,
        }

    def describe(self) -> str:
        cfg = self.config
        m = self.mean
        lines = [
            f"{cfg.name} on {cfg.scenario} ({cfg.sensor} radios), {len(self.runs)} seeds; "
            f"target distance {self.target_distance_m:.2f} m ({self.target_source})",
            "  seed  angle MAE  dist mean  dist MAE  min dist  speed std  accel rms  jerk rms  stops",
        ]
        rows = [(str(r.seed), r.metrics.as_dict()) for r in self.runs] + [("mean", m)]
        for label, d in rows:
            lines.append(
                f"  {label:>4}  {_f(d['angle_mae_deg'], 7, 2)}°  {_f(d['distance_mean_m'], 7, 2)} m"
                f"  {_f(d['distance_mae_m'], 6, 3)} m  {_f(d['min_distance_m'], 6, 2)} m"
                f"  {_f(d['speed_std'], 9, 3)}  {_f(d['accel_rms'], 9, 3)}  {_f(d['jerk_rms'], 8, 2)}"
                f"  {d['safety_stop_ticks']:5d}"
            )
        lines.append(f"  sessions in {cfg.out}")
        return "\n".join(lines)


def _f(value: float | None, width: int, digits: int) -> str:
    return f"{value:{width}.{digits}f}" if value is not None else f"{'-':>{width}}"


def resolve_controller(config: EvaluateConfig) -> tuple[SimulateConfig, float, str]:
    """The simulate settings for the controller, its target distance and where that came from.

    A checkpoint is loaded here (``trainer.errors.CheckpointError`` names the problem).
    """
    base = SimulateConfig(
        out=config.out,
        scenario=config.scenario,
        duration_s=config.duration_s,
        baseline=config.baseline,
        demonstrator=config.demonstrator,
    )
    if config.controller == "baseline":
        sim = replace(base, controller="baseline")
        target, source = config.baseline.follow_distance_m, "baseline follow_distance_m"
    elif config.controller == "expert":
        sim = replace(base, controller="expert")
        target, source = config.demonstrator.follow_distance_m, "demonstrator follow_distance_m"
    else:
        from trainer.policy import PolicyController

        policy = PolicyController.load(config.controller)
        sim = replace(base, controller="policy", policy=policy, policy_name=str(config.controller))
        target, source = policy.true_target_distance_m, "checkpoint (ground truth)"
        if not math.isfinite(target):
            target, source = policy.target_distance_m, "checkpoint (UWB ranges)"
    if config.target_distance_m is not None:
        target, source = config.target_distance_m, "given"
    return sim, target, source


def _stem(config: EvaluateConfig) -> str:
    sensor = "" if config.sensor == "nominal" else f"-{config.sensor}"
    radios = "" if config.hardware_seed is None else f"-radios{config.hardware_seed}"
    return f"{config.name}-{_slug(config.scenario)}{sensor}{radios}"


def session_path(config: EvaluateConfig, seed: int) -> Path:
    return config.out / f"{_stem(config)}-seed{seed}.mcap"


def summary_path(config: EvaluateConfig) -> Path:
    """Where ``followme evaluate`` writes the runs' metrics (JSON)."""
    return config.out / f"{_stem(config)}.json"


def _slug(scenario: str) -> str:
    return Path(scenario).stem if scenario.endswith(".csv") else scenario


def evaluate(config: EvaluateConfig, on_run: Callable[[RunRecord], None] | None = None) -> EvaluationResult:
    """Run and record every seed, measure each run, draw its figure. Returns the runs and their mean.

    Refuses (``FileExistsError``) to replace an existing session unless ``config.overwrite``.
    """
    sim, target, source = resolve_controller(config)
    config.out.mkdir(parents=True, exist_ok=True)
    paths = [session_path(config, seed) for seed in config.seeds]
    existing = [p for p in paths if p.exists()]
    if existing and not config.overwrite:
        raise FileExistsError(f"{existing[0]} exists; pass --overwrite to replace the runs")
    sensor = UwbSensorConfig.profile(config.sensor)
    runs = []
    for seed, path in zip(config.seeds, paths, strict=True):
        path.unlink(missing_ok=True)
        run_simulation(
            replace(
                sim,
                out=path,
                seed=seed,
                session_name=f"evaluate {config.name} on {config.scenario} (seed {seed})",
                sim=SimConfig(
                    scenario=config.scenario,
                    seed=seed,
                    duration_s=config.duration_s,
                    sensor=sensor,
                    hardware_seed=config.hardware_seed,
                ),
            )
        )
        series = run_series(read_session(path))
        metrics = run_metrics(series, target)
        figure = None
        if config.figures:
            from app.evaluation.figures import run_figure

            figure = run_figure(
                series,
                path.with_suffix(".png"),
                title=f"{config.name} on {config.scenario}, seed {seed}",
                target_distance_m=target,
            )
        record = RunRecord(seed, path, metrics, series, figure)
        runs.append(record)
        if on_run is not None:
            on_run(record)
    return EvaluationResult(config, target, source, runs)


__all__ = [
    "BUILTIN_CONTROLLERS",
    "EvaluateConfig",
    "EvaluationResult",
    "RunRecord",
    "evaluate",
    "resolve_controller",
    "session_path",
    "summary_path",
]
