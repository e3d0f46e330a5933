"""One DAgger round in the simulator, and what each weighting makes of it.

``followme dagger --out DIR``:

1. records a short demonstration (30 s of the ``random`` drive, the demonstrator as the human; plain
   behaviour cloning by default, so that the weak policy has seen no recoveries) and trains a *weak*
   LSTM-RA policy on it;
2. lets that policy drive new paths (``corners`` by default: random straight walks joined by turns in
   place, ``round_s`` seconds each, so the experiments' courses stay unseen) in ``autonomous`` mode
   while the simulated operator (:mod:`app.sim.takeover`) takes over whenever it errs: the session
   records the interventions, with the policy's prediction beside each;
3. retrains on demonstration + round with each weighting (``none``, ``iwr``, ``sirius``,
   :mod:`trainer.weighting`), with the weak policy's training seed;
4. evaluates the weak policy and the three retrained ones with ``followme evaluate``'s runner on the
   paper's experiments (eight, square, line) over the simulation seeds, on the demonstrations' radios.

Steps 1-4 are one *replicate*; one runs per training seed (``train_seeds``) and the table gives their
mean, because one LSTM's closed-loop angle MAE moves by more from seed to seed than one round changes
it (docs/results.md, Table II).

Writes ``dagger.md`` (the table), ``dagger.json`` (every figure, per replicate too), the sessions and
the checkpoints.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from app.evaluation.metrics import RunMetrics, aggregate
from app.evaluation.runner import EvaluateConfig
from app.experiments.evaluations import merge_seeds, seed_tasks
from app.experiments.practice import drive_practice_round, round_summary
from app.experiments.runs import SerialRunner, Task, TaskRunner
from app.experiments.table1 import make_demonstration
from app.experiments.table2 import EXPERIMENTS
from app.experiments.training_tasks import TrainSpec, train_checkpoint
from app.sim.takeover import TakeoverConfig
from trainer.config import TrainConfig
from trainer.weighting import WEIGHTINGS, WeightingName


@dataclass(frozen=True)
class DaggerConfig:
    out: Path
    demo_s: float = 30.0
    demo_seed: int = 0
    round_s: float = 120.0
    perturb: bool = False
    """DART-perturbed demonstrations (``followme simulate --perturb``) for the weak policy."""
    round_seeds: tuple[int, ...] = (11, 12, 13)
    """One autonomous session per seed and round scenario, per replicate."""
    round_scenarios: tuple[str, ...] = ("corners",)
    """Where the round drives: ``random`` or ``corners`` paths of ``round_s`` each (other seeds than
    the demonstration's: new paths), or named courses driven once each (the experiments' own courses, for
    a round practised where the policy is then evaluated, with other seeds than the evaluation's)."""
    train_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """One replicate per seed: its weak policy, its round and its retrained policies."""
    seeds: tuple[int, ...] = (0, 1, 2)
    experiments: tuple[str, ...] = EXPERIMENTS
    weightings: tuple[WeightingName, ...] = WEIGHTINGS
    epochs: int | None = None
    takeover: TakeoverConfig = field(default_factory=TakeoverConfig)


def _train_spec(
    sessions: list[Path], out: Path, weighting: WeightingName, seed: int, config: DaggerConfig
) -> TrainSpec:
    return TrainSpec(
        tuple(str(p) for p in sessions),
        str(out),
        TrainConfig(
            model="lstm",
            inputs="RA",
            seed=seed,
            test_fraction=0.05,
            epochs=config.epochs,
            weighting=weighting,
        ),
    )


def _evaluations(checkpoint: Path, label: str, target: float, config: DaggerConfig) -> list[EvaluateConfig]:
    return [
        EvaluateConfig(
            controller=str(checkpoint),
            scenario=experiment,
            out=config.out / "runs" / label,
            seeds=config.seeds,
            hardware_seed=config.demo_seed,
            target_distance_m=target,
            label=label.replace("/", "-"),
            figures=False,
            overwrite=True,
        )
        for experiment in config.experiments
    ]


@dataclass(frozen=True)
class _RoundSpec:
    """The weak policy drives one path with the simulated operator taking over when it errs, on the
    chair of the demonstrations (its radios' biases and offsets, see table2)."""

    policy: str
    session: str
    scenario: str
    seed: int
    duration_s: float
    hardware_seed: int
    takeover: TakeoverConfig


def _drive_round(spec: _RoundSpec) -> str:
    drive_practice_round(
        Path(spec.policy),
        Path(spec.session),
        scenario=spec.scenario,
        seed=spec.seed,
        duration_s=spec.duration_s,
        hardware_seed=spec.hardware_seed,
        takeover=spec.takeover,
    )
    return spec.session


def run_dagger(config: DaggerConfig, runner: TaskRunner | None = None) -> dict[str, Any]:
    """Every replicate's steps as tasks of ``runner`` (default: one after another here), phase by phase
    across replicates: the weak policies, the rounds, the retrainings, the evaluations (one task per
    checkpoint, experiment and simulation seed). A failed task stops the study after its phase."""
    runner = runner or SerialRunner()
    config.out.mkdir(parents=True, exist_ok=True)
    demo, stats = make_demonstration(config.out, config.demo_seed, config.demo_s, config.perturb)
    target = stats["distance_mean_m"]
    takeover = replace(config.takeover, target_distance_m=target)
    weak_label = f"weak ({config.demo_s:.0f} s of demos)"
    folders = {seed: config.out / f"seed{seed}" for seed in config.train_seeds}
    weak_done = runner.run_all(
        "train weak",
        [
            Task(
                f"seed {seed} weak policy",
                train_checkpoint,
                (_train_spec([demo], folders[seed] / "policies" / "weak", "none", seed, config),),
            )
            for seed in config.train_seeds
        ],
    )
    weak = {seed: Path(weak_done[f"seed {seed} weak policy"]) for seed in config.train_seeds}
    round_specs = {
        f"seed {seed} round {scenario} seed {r}": (
            seed,
            _RoundSpec(
                str(weak[seed]),
                str(folders[seed] / f"round-{scenario}-seed{r}.mcap"),
                scenario,
                r,
                config.round_s,
                config.demo_seed,
                takeover,
            ),
        )
        for seed in config.train_seeds
        for scenario in config.round_scenarios
        for r in config.round_seeds
    }
    driven = runner.run_all("round", [Task(n, _drive_round, (spec,)) for n, (_, spec) in round_specs.items()])
    rounds = {
        seed: [Path(driven[n]) for n, (s, _) in round_specs.items() if s == seed]
        for seed in config.train_seeds
    }
    retrain = {
        (seed, weighting): _train_spec(
            [demo, *rounds[seed]], folders[seed] / "policies" / f"dagger-{weighting}", weighting, seed, config
        )
        for seed in config.train_seeds
        for weighting in config.weightings
    }
    runner.run_all(
        "retrain",
        [Task(f"seed {s} retrain {w}", train_checkpoint, (spec,)) for (s, w), spec in retrain.items()],
    )
    checkpoints = {
        seed: {
            weak_label: weak[seed],
            **{f"+1 round, {w}": Path(retrain[(seed, w)].checkpoint) for w in config.weightings},
        }
        for seed in config.train_seeds
    }
    evaluations = {
        (seed, label): _evaluations(checkpoint, f"seed{seed}/{checkpoint.name}", target, config)
        for seed, by_label in checkpoints.items()
        for label, checkpoint in by_label.items()
    }

    def tasks_of(ev: EvaluateConfig) -> list[Task]:
        return seed_tasks(ev, f"{ev.name} on {ev.scenario}")

    done = runner.run_all("evaluate", [t for evs in evaluations.values() for ev in evs for t in tasks_of(ev)])
    pooled: dict[str, dict[str, list[RunMetrics]]] = {}
    replicates: list[dict[str, Any]] = []
    for seed in config.train_seeds:
        rows: dict[str, Any] = {}
        for label in checkpoints[seed]:
            runs: dict[str, list[RunMetrics]] = {}
            for ev in evaluations[(seed, label)]:
                merged = merge_seeds(ev, [done[t.name] for t in tasks_of(ev)])
                runs[ev.scenario] = [r.metrics for r in merged.runs]
            rows[label] = {e: aggregate(r) for e, r in runs.items()}
            for experiment, metrics in runs.items():
                pooled.setdefault(label, {}).setdefault(experiment, []).extend(metrics)
        replicates.append(
            {"train_seed": seed, "rounds": [round_summary(p) for p in rounds[seed]], "rows": rows}
        )
    report = {
        "demonstration": {
            "path": demo.name,
            "seconds": config.demo_s,
            "seed": config.demo_seed,
            "perturbed": config.perturb,
            **stats,
        },
        "target_distance_m": target,
        "round_scenarios": list(config.round_scenarios),
        "round_seeds": list(config.round_seeds),
        "seeds": list(config.seeds),
        "train_seeds": list(config.train_seeds),
        "experiments": list(config.experiments),
        "takeover": vars(takeover),
        "replicates": replicates,
        "rows": {label: {e: aggregate(r) for e, r in by.items()} for label, by in pooled.items()},
    }
    (config.out / "dagger.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    (config.out / "dagger.md").write_text(format_dagger(report))
    return report


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _table(rows: dict[str, Any], experiments: list[str], baseline: str | None = None) -> list[str]:
    """Angle / distance MAE per experiment; with ``baseline``, a second line per row with the change."""
    lines = [
        "| policy | " + " | ".join(f"{e}: angle MAE ° | {e}: distance MAE m" for e in experiments) + " |",
        "|---|" + "---|---|" * len(experiments),
    ]
    for label, figures in rows.items():
        cells = []
        for e in experiments:
            angle, distance = figures[e]["angle_mae_deg"], figures[e]["distance_mae_m"]
            if baseline is not None and label != baseline:
                before = rows[baseline][e]
                cells += [
                    f"{_cell(angle, 2)} ({angle - before['angle_mae_deg']:+.2f})",
                    f"{_cell(distance, 3)} ({distance - before['distance_mae_m']:+.3f})",
                ]
            else:
                cells += [_cell(angle, 2), _cell(distance, 3)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def format_dagger(report: dict[str, Any]) -> str:
    experiments = report["experiments"]
    rounds = [r for replicate in report["replicates"] for r in replicate["rounds"]]
    autonomous_s = sum(r["ticks"] for r in rounds) / 50
    corrections_s = sum(r["intervention_ticks"] for r in rounds) / 50
    demo = report["demonstration"]
    weak = next(iter(report["rows"]))
    lines = [
        "# One DAgger round: closed-loop errors before and after, per weighting",
        "",
        f"Weak policy: LSTM-RA on {demo['seconds']:.0f} s of demonstrations"
        f"{' (DART-perturbed)' if demo['perturbed'] else ''}. Rounds on "
        f"{', '.join(report['round_scenarios'])} (seeds {report['round_seeds']}): "
        f"{autonomous_s:.0f} s autonomous over {len(report['replicates'])} replicates "
        f"(training seeds {report['train_seeds']}), "
        f"{sum(r['takeovers'] for r in rounds)} takeovers, {corrections_s:.0f} s of corrections "
        f"({100 * corrections_s / max(autonomous_s, 1e-9):.0f} %). Figures pool every replicate's runs "
        f"over simulation seeds {report['seeds']}; in brackets, the change from the weak policy. "
        f"Target distance {report['target_distance_m']:.2f} m.",
        "",
        *_table(report["rows"], experiments, baseline=weak),
        "",
        "## Per replicate",
    ]
    for replicate in report["replicates"]:
        lines += [
            "",
            f"Training seed {replicate['train_seed']}:",
            "",
            *_table(replicate["rows"], experiments),
        ]
    return "\n".join(lines) + "\n"


__all__ = ["DaggerConfig", "format_dagger", "run_dagger"]
