"""The paper's Table I, reproduced in the simulator: offline MSE per model and input set.

``followme table1`` makes the paper's demonstration set (110 s of the ``random`` scenario driven by the
synthetic demonstrator, the leader 1 to 3.4 m away), trains every model × input set of Table I for a
number of iterations (training seeds 0..n-1, the same demonstration, as the paper averages over 10
iterations), and writes ``table1.md`` (mean ± std beside the paper's figures) and ``table1.json``.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.experiments.demonstrations import record_demonstration
from app.sim.disturbance import DisturbanceConfig
from app.sim.recipe import DemonstrationRecipe
from trainer.config import PresetName, TrainConfig
from trainer.features import InputSet
from trainer.policies import ModelName
from trainer.train import train

Row = tuple[ModelName, InputSet]

ROWS: tuple[Row, ...] = (
    ("mlp", "R"),
    ("mlp", "A"),
    ("mlp", "RA"),
    ("lstm", "R"),
    ("lstm", "A"),
    ("lstm", "RA"),
    ("svm", "RA"),
)
"""Table I's rows: (model, input set)."""

PAPER: dict[Row, tuple[float, float]] = {
    ("mlp", "R"): (0.0419, 0.0429),
    ("mlp", "A"): (0.0551, 0.0546),
    ("mlp", "RA"): (0.0492, 0.0509),
    ("lstm", "R"): (0.0267, 0.0278),
    ("lstm", "A"): (0.0293, 0.0306),
    ("lstm", "RA"): (0.0154, 0.0160),
    ("svm", "RA"): (0.0422, 0.0437),
}
"""The paper's Table I (train MSE, test MSE), averaged over its 10 iterations, real demonstrations."""

_INPUT_NAMES = {"R": "R1, R2", "A": "A1, A2", "RA": "R1, R2, A1, A2"}


@dataclass(frozen=True)
class Table1Config:
    out: Path
    iterations: int = 10
    preset: PresetName = "default"
    demo_seed: int = 0
    demo_duration_s: float = 110.0
    epochs: int | None = None
    """Caps the torch models' epochs (tests and quick looks); ``None``: the preset's."""
    rows: tuple[Row, ...] = ROWS
    perturb: bool = True
    """Record the demonstrations with a DART-style disturbance (see :func:`make_demonstration`)."""

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        unknown = [row for row in self.rows if row not in PAPER]
        if unknown:
            raise ValueError(f"not rows of Table I: {unknown}")


@dataclass
class RowResult:
    model: ModelName
    inputs: InputSet
    train_mse: list[float] = field(default_factory=list)
    test_mse: list[float] = field(default_factory=list)
    mean_predictor_test_mse: list[float] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        paper_train, paper_test = PAPER[(self.model, self.inputs)]
        return {
            "model": self.model,
            "inputs": self.inputs,
            "iterations": len(self.test_mse),
            "train_mse_mean": statistics.fmean(self.train_mse),
            "train_mse_std": _std(self.train_mse),
            "test_mse_mean": statistics.fmean(self.test_mse),
            "test_mse_std": _std(self.test_mse),
            "mean_predictor_test_mse": statistics.fmean(self.mean_predictor_test_mse),
            "seconds_mean": statistics.fmean(self.seconds),
            "paper_train_mse": paper_train,
            "paper_test_mse": paper_test,
            "train_mse": self.train_mse,
            "test_mse": self.test_mse,
        }


def _std(values: list[float]) -> float:
    return statistics.stdev(values) if len(values) > 1 else 0.0


def make_demonstration(
    folder: Path, seed: int, duration_s: float, perturb: bool = True
) -> tuple[Path, dict[str, float]]:
    """Record the demonstration set (the synthetic demonstrator on ``random``); return it and its ranges.

    ``perturb``: DART-style, the chair executes the demonstrator's command plus a small disturbance
    (:mod:`app.sim.disturbance`), so the demonstrations show recoveries; the recorded command is the
    demonstrator's own.
    """
    recipe = DemonstrationRecipe("random", duration_s, DisturbanceConfig() if perturb else None)
    path = folder / f"demo-random-seed{seed}{'-perturbed' if perturb else ''}.mcap"
    return record_demonstration(folder, seed, recipe, path)


def run_table1(config: Table1Config, on_run: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train every row for every iteration; write ``table1.json`` and ``table1.md``; return the JSON.

    ``on_run`` is told about each finished run (a progress bar's hook).
    """
    config.out.mkdir(parents=True, exist_ok=True)
    demo, demo_stats = make_demonstration(
        config.out, config.demo_seed, config.demo_duration_s, config.perturb
    )
    results = []
    for model, inputs in config.rows:
        row = RowResult(model, inputs)
        for seed in range(config.iterations):
            result = train(
                [demo],
                TrainConfig(
                    model=model, inputs=inputs, preset=config.preset, seed=seed, epochs=config.epochs
                ),
            )
            row.train_mse.append(result.train_mse)
            row.test_mse.append(result.test_mse)
            row.mean_predictor_test_mse.append(result.mean_predictor_test_mse)
            row.seconds.append(result.seconds)
            if on_run is not None:
                on_run(f"{model.upper()} {inputs} seed {seed}: test MSE {result.test_mse:.4f}")
        results.append(row.summary())
    report = {
        "preset": config.preset,
        "iterations": config.iterations,
        "demonstration": {
            "path": demo.name,
            "seed": config.demo_seed,
            "perturbed": config.perturb,
            **demo_stats,
        },
        "rows": results,
    }
    (config.out / "table1.json").write_text(json.dumps(report, indent=2) + "\n")
    (config.out / "table1.md").write_text(format_table1(report))
    return report


def format_table1(report: dict[str, Any]) -> str:
    demo = report["demonstration"]
    lines = [
        f"# Table I, reproduced (preset `{report['preset']}`, {report['iterations']} iterations)",
        "",
        f"Demonstration: {demo['seconds']:.0f} s of the `random` scenario (seed {demo['seed']}), the "
        f"synthetic demonstrator driving{' (DART-perturbed chair)' if demo.get('perturbed') else ''}; "
        f"leader {demo['distance_min_m']:.2f}–{demo['distance_max_m']:.2f} m "
        f"away (mean {demo['distance_mean_m']:.2f} m). MSE over (v, ω) in (m/s)² and (rad/s)², "
        "chronological 80/20 split. The paper's figures are from real demonstrations.",
        "",
        "| Model | Inputs | Train MSE | Test MSE | Paper train | Paper test "
        "| Mean predictor (test) | s per run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    best = min(r["test_mse_mean"] for r in report["rows"])
    for r in report["rows"]:
        test = f"{r['test_mse_mean']:.4f} ± {r['test_mse_std']:.4f}"
        if math.isclose(r["test_mse_mean"], best):
            test = f"**{test}**"
        lines.append(
            f"| {r['model'].upper()} | {_INPUT_NAMES[r['inputs']]} "
            f"| {r['train_mse_mean']:.4f} ± {r['train_mse_std']:.4f} | {test} "
            f"| {r['paper_train_mse']:.4f} | {r['paper_test_mse']:.4f} "
            f"| {r['mean_predictor_test_mse']:.4f} | {r['seconds_mean']:.1f} |"
        )
    return "\n".join(lines) + "\n"
