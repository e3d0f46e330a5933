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
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from app.evaluation.metrics import RunMetrics, aggregate
from app.evaluation.runner import EvaluateConfig, evaluate
from app.experiments.practice import drive_practice_round, round_summary
from app.experiments.table1 import make_demonstration
from app.experiments.table2 import EXPERIMENTS
from app.sim.takeover import TakeoverConfig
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


def _train(
    sessions: list[Path], out: Path, weighting: WeightingName, seed: int, config: DaggerConfig
) -> Path:
    from trainer.checkpoint import save_checkpoint
    from trainer.config import TrainConfig
    from trainer.train import train

    if (out / "checkpoint.json").exists():
        return out
    result = train(
        sessions,
        TrainConfig(
            model="lstm",
            inputs="RA",
            seed=seed,
            test_fraction=0.05,
            epochs=config.epochs,
            weighting=weighting,
        ),
    )
    save_checkpoint(result, out, overwrite=True)
    return out


def _evaluate(
    checkpoint: Path, label: str, target: float, config: DaggerConfig
) -> dict[str, list[RunMetrics]]:
    runs: dict[str, list[RunMetrics]] = {}
    for experiment in config.experiments:
        result = evaluate(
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
        )
        runs[experiment] = [r.metrics for r in result.runs]
    return runs


def _drive_round(
    policy: Path, scenario: str, seed: int, out: Path, *, takeover: TakeoverConfig, config: DaggerConfig
) -> Path:
    """The weak policy drives one path with the simulated operator taking over when it errs, on the
    chair of the demonstrations (its radios' biases and offsets, see table2)."""
    return drive_practice_round(
        policy,
        out / f"round-{scenario}-seed{seed}.mcap",
        scenario=scenario,
        seed=seed,
        duration_s=config.round_s,
        hardware_seed=config.demo_seed,
        takeover=takeover,
    )


def run_dagger(config: DaggerConfig, on_step: Callable[[str], None] | None = None) -> dict[str, Any]:
    def step(text: str) -> None:
        if on_step is not None:
            on_step(text)

    config.out.mkdir(parents=True, exist_ok=True)
    demo, stats = make_demonstration(config.out, config.demo_seed, config.demo_s, config.perturb)
    target = stats["distance_mean_m"]
    takeover = replace(config.takeover, target_distance_m=target)
    weak_label = f"weak ({config.demo_s:.0f} s of demos)"
    pooled: dict[str, dict[str, list[RunMetrics]]] = {}
    replicates: list[dict[str, Any]] = []
    for seed in config.train_seeds:
        folder = config.out / f"seed{seed}"
        weak = _train([demo], folder / "policies" / "weak", "none", seed, config)
        step(f"seed {seed}: trained the weak policy")
        rounds = [
            _drive_round(weak, scenario, r, folder, takeover=takeover, config=config)
            for scenario in config.round_scenarios
            for r in config.round_seeds
        ]
        step(f"seed {seed}: drove the round")
        checkpoints = {weak_label: weak}
        for weighting in config.weightings:
            name = f"+1 round, {weighting}"
            checkpoints[name] = _train(
                [demo, *rounds], folder / "policies" / f"dagger-{weighting}", weighting, seed, config
            )
        step(f"seed {seed}: retrained")
        rows: dict[str, Any] = {}
        for label, checkpoint in checkpoints.items():
            runs = _evaluate(checkpoint, f"seed{seed}/{checkpoint.name}", target, config)
            rows[label] = {e: aggregate(r) for e, r in runs.items()}
            for experiment, metrics in runs.items():
                pooled.setdefault(label, {}).setdefault(experiment, []).extend(metrics)
        step(f"seed {seed}: evaluated")
        replicates.append({"train_seed": seed, "rounds": [round_summary(p) for p in rounds], "rows": rows})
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
