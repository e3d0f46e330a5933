"""The paper's Table II, reproduced in the simulator: learned policies driving, against the baseline.

``followme table2`` records the paper's demonstration set (the Table I one: 110 s of ``random``, the
synthetic demonstrator driving), trains the rows of Table II on it (LSTM on R, A and RA; MLP and SVM on
RA), and lets each of them, the hand-tuned baseline and the demonstrator itself drive the paper's three
experiments (``eight``, ``square``, ``line``) over several seeds, every run recorded. Every row is judged
against the same target distance: the demonstrations' mean true following distance (what a policy
learned to keep), and every run uses the radios the demonstrations were recorded with (their bias,
noise level and angle offset), as the paper's chair did. Then the robustness rows: LSTM-RA, the baseline
and the demonstrator again with harsher radios (:meth:`app.sim.uwb.UwbSensorConfig.profile`) and with
other radios (each seed its own devices, ``other-radios``).

Writes ``table2.md`` (the paper's columns with its figures beside ours, then comfort and robustness
tables), ``table2.json`` (every run's metrics), boxplots of angular offset and linear speed per
controller (``boxplot-angle.png``, ``boxplot-speed.png``), each run's session and figure under ``runs/``
and the checkpoints under ``policies/``. Finished checkpoints are reused, so an interrupted run resumes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from app.evaluation.metrics import RunSeries
from app.evaluation.runner import EvaluateConfig, EvaluationResult
from app.experiments.evaluations import merge_seeds, seed_tasks
from app.experiments.runs import SerialRunner, Task, TaskRunner
from app.experiments.table1 import make_demonstration
from app.experiments.training_tasks import TrainSpec, train_checkpoint
from trainer.config import PresetName, TrainConfig
from trainer.features import InputSet
from trainer.policies import ModelName

Row = tuple[ModelName, InputSet]

ROWS: tuple[Row, ...] = (("lstm", "R"), ("lstm", "A"), ("lstm", "RA"), ("mlp", "RA"), ("svm", "RA"))
"""Table II's rows: (model, input set)."""

EXPERIMENTS: tuple[str, ...] = ("eight", "square", "line")
"""Experiments 1-3: two 3 m loops, an 8 m square with corner stops, 30 m straight; 1.0 m/s."""

PAPER: dict[Row, tuple[tuple[float, float, float] | None, ...]] = {
    ("lstm", "R"): ((6.48, 1.90, 0.22), (7.93, 1.88, 0.21), None),
    ("lstm", "A"): ((6.81, 3.12, 1.1), (8.30, 2.26, 0.22), None),
    ("lstm", "RA"): ((4.41, 1.87, 0.23), (7.72, 1.77, 0.28), (1.18, 1.78, 0.27)),
    ("mlp", "RA"): ((8.19, 1.90, 0.16), (10.10, 1.92, 0.19), (2.62, 1.79, 0.26)),
    ("svm", "RA"): ((7.27, 1.85, 0.21), (9.25, 1.83, 0.23), (2.03, 1.78, 0.27)),
}
"""The paper's Table II per experiment: (angle MAE °, mean distance m, distance MAE m); None: not run."""

OTHER_RADIOS = "other-radios"
"""The robustness row whose radios (bias, noise level, angle offset) differ from the demonstrations'."""
ROBUSTNESS_PROFILES: tuple[str, ...] = ("noisy", "nlos", "dropouts", OTHER_RADIOS)
ROBUSTNESS_CONTROLLERS: tuple[str, ...] = ("lstm-RA", "baseline", "expert")


@dataclass(frozen=True)
class Table2Config:
    out: Path
    seeds: tuple[int, ...] = (0, 1, 2)
    """Simulation seeds: each trained policy drives each experiment once per seed."""
    preset: PresetName = "default"
    train_seeds: tuple[int, ...] = (0, 1, 2)
    """Training seeds: a row's figures pool every (training seed, simulation seed) run, because one
    training seed's closed-loop figures vary as much as the rows differ."""
    test_fraction: float = 0.05
    """Held back from training. Small: a policy that drives should learn from (nearly) everything; the
    offline test MSE is Table I's business."""
    perturb: bool = True
    """Record the demonstrations with a DART-style disturbance (``table1.make_demonstration``)."""
    demo_seed: int = 0
    demo_duration_s: float = 110.0
    epochs: int | None = None
    """Caps the torch models' epochs (tests and quick looks); ``None``: the preset's."""
    rows: tuple[Row, ...] = ROWS
    experiments: tuple[str, ...] = EXPERIMENTS
    robustness: tuple[str, ...] = ROBUSTNESS_PROFILES

    def __post_init__(self) -> None:
        if not self.seeds or not self.train_seeds:
            raise ValueError("at least one simulation seed and one training seed are needed")
        unknown = [row for row in self.rows if row not in PAPER]
        if unknown:
            raise ValueError(f"not rows of Table II: {unknown}")


def row_label(row: Row) -> str:
    return f"{row[0]}-{row[1]}"


def train_rows(config: Table2Config, demo: Path, runner: TaskRunner) -> dict[str, list[Path]]:
    """Train (or reuse) one checkpoint per row and training seed under ``out/policies``, one task each.

    Returns row label -> checkpoint directories (one per training seed).
    """
    folder = config.out / "policies"
    folder.mkdir(parents=True, exist_ok=True)
    specs = {
        f"train {row_label(row)} seed {seed}": (
            row_label(row),
            TrainSpec(
                (str(demo),),
                str(folder / f"{row_label(row)}-train{seed}"),
                TrainConfig(
                    model=row[0],
                    inputs=row[1],
                    preset=config.preset,
                    seed=seed,
                    epochs=config.epochs,
                    test_fraction=config.test_fraction,
                ),
            ),
        )
        for row in config.rows
        for seed in config.train_seeds
    }
    done = runner.run_all(
        "train", [Task(name, train_checkpoint, (spec,)) for name, (_, spec) in specs.items()]
    )
    checkpoints: dict[str, list[Path]] = {}
    for name, (label, _) in specs.items():
        checkpoints.setdefault(label, []).append(Path(done[name]))
    return checkpoints


def run_table2(config: Table2Config, runner: TaskRunner | None = None) -> dict[str, Any]:
    """Train, evaluate every controller on every experiment, write the report; return the JSON.

    Every training and every (controller, experiment, radios, seed) run is a task of ``runner``
    (default: one after another in this process); a failed task stops the study after its phase
    (:class:`~app.experiments.runs.TasksFailedError`) with what finished on disk.
    """
    from app.evaluation.figures import boxplots

    runner = runner or SerialRunner()
    config.out.mkdir(parents=True, exist_ok=True)
    demo, demo_stats = make_demonstration(
        config.out, config.demo_seed, config.demo_duration_s, config.perturb
    )
    checkpoints = train_rows(config, demo, runner)
    target = demo_stats["distance_mean_m"]  # the demonstration's mean true distance, all ticks
    controllers: dict[str, list[str]] = {
        label: [str(p) for p in paths] for label, paths in checkpoints.items()
    }
    controllers["baseline"] = ["baseline"]
    controllers["expert"] = ["expert"]

    def configs(label: str, experiment: str, profile: str) -> list[EvaluateConfig]:
        # The paper's policies drove the chair they learned on: every run here uses the radios of the
        # demonstration (its seed's devices), except the robustness row that gives each seed its own.
        sensor = "nominal" if profile == OTHER_RADIOS else profile
        hardware = None if profile == OTHER_RADIOS else config.demo_seed
        return [
            EvaluateConfig(
                controller=controller,
                scenario=experiment,
                out=config.out / "runs" / label,
                seeds=config.seeds,
                sensor=sensor,
                hardware_seed=hardware,
                radios="each",  # with hardware None: each seed's own radios, not the checkpoint's
                target_distance_m=target,
                label=Path(controller).name if controller not in ("baseline", "expert") else label,
                figures=profile == "nominal",
                overwrite=True,
            )
            for controller in controllers[label]
        ]

    cells = [(label, e, "nominal") for e in config.experiments for label in controllers]
    cells += [
        (label, e, profile)
        for profile in config.robustness
        for e in config.experiments
        for label in ROBUSTNESS_CONTROLLERS
        if label in controllers
    ]
    planned = {cell: configs(*cell) for cell in cells}
    tasks = [
        task
        for (label, e, profile), evaluations in planned.items()
        for ev in evaluations
        for task in seed_tasks(ev, f"{ev.name} on {e} ({profile})")
    ]
    done = runner.run_all("drive", tasks)

    def run(label: str, experiment: str, profile: str) -> EvaluationResult:
        results = [
            merge_seeds(ev, [done[t.name] for t in seed_tasks(ev, f"{ev.name} on {experiment} ({profile})")])
            for ev in planned[(label, experiment, profile)]
        ]
        first = results[0]
        if len(results) == 1:
            return first
        # One row pools its policies' runs; name the row, not its first checkpoint.
        pooled = replace(first.config, controller=label, label=label)
        return replace(first, config=pooled, runs=[run for result in results for run in result.runs])

    nominal: dict[str, dict[str, EvaluationResult]] = {
        e: {label: run(label, e, "nominal") for label in controllers} for e in config.experiments
    }
    robust: dict[str, dict[str, dict[str, EvaluationResult]]] = {
        profile: {
            e: {label: run(label, e, profile) for label in ROBUSTNESS_CONTROLLERS if label in controllers}
            for e in config.experiments
        }
        for profile in config.robustness
    }
    series: dict[str, dict[str, list[RunSeries]]] = {
        e: {label: [r.series for r in res.runs] for label, res in nominal[e].items()}
        for e in config.experiments
    }
    boxplots(
        series, config.out / "boxplot-angle.png", quantity="angle", title="|angular offset| per controller"
    )
    boxplots(series, config.out / "boxplot-speed.png", quantity="speed", title="linear speed per controller")

    report = {
        "preset": config.preset,
        "seeds": list(config.seeds),
        "train_seeds": list(config.train_seeds),
        "test_fraction": config.test_fraction,
        "target_distance_m": target,
        "demonstration": {
            "path": demo.name,
            "seed": config.demo_seed,
            "perturbed": config.perturb,
            **demo_stats,
        },
        "experiments": list(config.experiments),
        "controllers": {
            label: {e: nominal[e][label].as_dict() for e in config.experiments} for label in controllers
        },
        "robustness": {
            profile: {
                label: {e: robust[profile][e][label].as_dict()["mean"] for e in config.experiments}
                for label in next(iter(robust[profile].values()))
            }
            for profile in config.robustness
        },
        "paper": {
            row_label(row): {
                e: list(cell) if cell else None for e, cell in zip(EXPERIMENTS, PAPER[row], strict=True)
            }
            for row in config.rows
        },
    }
    (config.out / "table2.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    (config.out / "table2.md").write_text(format_table2(report))
    return report


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def format_table2(report: dict[str, Any]) -> str:
    experiments = report["experiments"]
    seeds = report["seeds"]
    demo = report["demonstration"]
    lines = [
        f"# Table II, reproduced (preset `{report['preset']}`, "
        f"simulation seeds {', '.join(map(str, seeds))}, "
        f"training seeds {', '.join(map(str, report['train_seeds']))})",
        "",
        f"Policies trained on the paper's demonstration set: {demo['seconds']:.0f} s of `random` (seed "
        f"{demo['seed']}), the synthetic demonstrator driving"
        f"{' a DART-perturbed chair' if demo.get('perturbed') else ''}, "
        f"{100 * (1 - report['test_fraction']):.0f} % of it for training. Each trained policy (one per "
        "training seed) and the two references drive each experiment once per simulation seed; figures "
        "are means over all those runs, from ground truth. Distance "
        f"MAE against {report['target_distance_m']:.2f} m for every row (the demonstrations' mean true "
        "following distance). Ours, then the paper's (real chair) in brackets.",
        "",
        "| Model | Inputs | "
        + " | ".join(f"Exp {i + 1} ({e}) MAE ° | Mean m | MAE m" for i, e in enumerate(experiments))
        + " |",
        "|---|---|" + "---|---|---|" * len(experiments),
    ]
    paper = report["paper"]
    for label, per_experiment in report["controllers"].items():
        model, _, inputs = label.partition("-")
        cells = []
        for e in experiments:
            mean = per_experiment[e]["mean"]
            ref = paper.get(label, {}).get(e)
            values = (mean["angle_mae_deg"], mean["distance_mean_m"], mean["distance_mae_m"])
            for k, (value, digits) in enumerate(zip(values, (2, 2, 3), strict=True)):
                ours = _cell(value, digits)
                cells.append(f"{ours} ({ref[k]})" if ref else ours)
        name = {"baseline": "Baseline (hand-tuned)", "expert": "Demonstrator"}.get(label, model.upper())
        lines.append(f"| {name} | {inputs or '-'} | " + " | ".join(cells) + " |")

    lines += [
        "",
        "## Ride comfort and safety (means over seeds; minimum distance: the closest any seed came)",
        "",
        "| Controller | "
        + " | ".join(f"{e}: accel rms | jerk rms | speed std | min dist" for e in experiments)
        + " |",
        "|---|" + "---|---|---|---|" * len(experiments),
    ]
    for label, per_experiment in report["controllers"].items():
        cells = []
        for e in experiments:
            mean = per_experiment[e]["mean"]
            cells += [
                _cell(mean["accel_rms"], 3),
                _cell(mean["jerk_rms"], 2),
                _cell(mean["speed_std"], 3),
                _cell(mean["min_distance_m"], 2),
            ]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    if report["robustness"]:
        lines += [
            "",
            "## Robustness: harsher radios, and other radios than the demonstrations' "
            "(angle MAE ° / distance MAE m / min distance m / safety-stop ticks)",
            "",
            "| Radios | Controller | " + " | ".join(experiments) + " |",
            "|---|---|" + "---|" * len(experiments),
        ]
        for profile, per_label in report["robustness"].items():
            for label, per_experiment in per_label.items():
                cells = [
                    f"{_cell(m['angle_mae_deg'], 2)} / {_cell(m['distance_mae_m'], 3)} / "
                    f"{_cell(m['min_distance_m'], 2)} / {m['safety_stop_ticks']}"
                    for m in (per_experiment[e] for e in experiments)
                ]
                lines.append(f"| {profile} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


__all__ = ["EXPERIMENTS", "PAPER", "ROWS", "Table2Config", "format_table2", "run_table2"]
