"""One DAgger round in the simulator, and what each weighting makes of it.

``followme dagger --out DIR``:

1. records a short demonstration (30 s of the ``random`` drive, DART-perturbed, the demonstrator as
   the human) and trains a *weak* LSTM-RA policy on it;
2. lets that policy drive ``random`` paths (``round_s`` seconds, other seeds than the demonstration's)
   in ``autonomous`` mode while the simulated operator (:mod:`app.sim.takeover`) takes over whenever
   it errs: the session records the interventions, with the policy's prediction beside each;
3. retrains on demonstration + round with each weighting (``none``, ``iwr``, ``sirius``,
   :mod:`trainer.weighting`), same training seed;
4. evaluates the weak policy and the three retrained ones with ``followme evaluate``'s runner on the
   paper's experiments (eight, square, line) over the simulation seeds, on the demonstrations' radios.

Writes ``dagger.md`` (the table), ``dagger.json`` (every figure), the sessions and the checkpoints.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from app.evaluation.runner import EvaluateConfig, evaluate
from app.experiments.table1 import make_demonstration
from app.experiments.table2 import EXPERIMENTS
from app.sim.takeover import TakeoverConfig
from app.sim.world import SimConfig
from app.simulate import SimulateConfig, run_simulation
from trainer.weighting import WEIGHTINGS, WeightingName


@dataclass(frozen=True)
class DaggerConfig:
    out: Path
    demo_s: float = 30.0
    demo_seed: int = 0
    round_s: float = 120.0
    round_seeds: tuple[int, ...] = (11, 12)
    """One autonomous session per seed (``random`` paths of ``round_s`` each)."""
    train_seed: int = 0
    seeds: tuple[int, ...] = (0, 1, 2)
    experiments: tuple[str, ...] = EXPERIMENTS
    weightings: tuple[WeightingName, ...] = WEIGHTINGS
    epochs: int | None = None
    takeover: TakeoverConfig = field(default_factory=TakeoverConfig)


def _train(sessions: list[Path], out: Path, weighting: WeightingName, config: DaggerConfig) -> Path:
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
            seed=config.train_seed,
            test_fraction=0.05,
            epochs=config.epochs,
            weighting=weighting,
        ),
    )
    save_checkpoint(result, out, overwrite=True)
    return out


def _evaluate(checkpoint: Path, label: str, target: float, config: DaggerConfig) -> dict[str, Any]:
    figures: dict[str, Any] = {}
    for experiment in config.experiments:
        result = evaluate(
            EvaluateConfig(
                controller=str(checkpoint),
                scenario=experiment,
                out=config.out / "runs" / label,
                seeds=config.seeds,
                hardware_seed=config.demo_seed,
                target_distance_m=target,
                label=label,
                figures=False,
                overwrite=True,
            )
        )
        figures[experiment] = result.mean
    return figures


def run_dagger(config: DaggerConfig, on_step: Callable[[str], None] | None = None) -> dict[str, Any]:
    from trainer.policy import PolicyController

    def step(text: str) -> None:
        if on_step is not None:
            on_step(text)

    config.out.mkdir(parents=True, exist_ok=True)
    demo, stats = make_demonstration(config.out, config.demo_seed, config.demo_s, True)
    target = stats["distance_mean_m"]
    weak = _train([demo], config.out / "policies" / "weak", "none", config)
    step("trained the weak policy")
    takeover = replace(config.takeover, target_distance_m=target)
    rounds: list[Path] = []
    round_stats: list[dict[str, Any]] = []
    for seed in config.round_seeds:
        path = config.out / f"round-seed{seed}.mcap"
        if path.exists():
            path.unlink()
        result = run_simulation(
            SimulateConfig(
                out=path,
                scenario="random",
                controller="policy",
                duration_s=config.round_s,
                seed=seed,
                policy=PolicyController.load(weak),
                policy_name=str(weak),
                takeover=takeover,
                # the chair of the demonstrations: its radios' biases and offsets (see table2)
                sim=SimConfig(
                    scenario="random", seed=seed, duration_s=config.round_s, hardware_seed=config.demo_seed
                ),
            )
        )
        rounds.append(path)
        round_stats.append(_round_summary(path, result.ticks))
        step(f"round on seed {seed}")
    retrained = {
        w: _train([demo, *rounds], config.out / "policies" / f"dagger-{w}", w, config)
        for w in config.weightings
    }
    step("retrained")
    rows = {f"weak ({config.demo_s:.0f} s of demos)": _evaluate(weak, "weak", target, config)}
    for weighting, checkpoint in retrained.items():
        rows[f"+1 round, {weighting}"] = _evaluate(checkpoint, f"dagger-{weighting}", target, config)
        step(f"evaluated {weighting}")
    report = {
        "demonstration": {"path": demo.name, "seconds": config.demo_s, "seed": config.demo_seed, **stats},
        "rounds": round_stats,
        "target_distance_m": target,
        "seeds": list(config.seeds),
        "experiments": list(config.experiments),
        "takeover": vars(takeover),
        "rows": rows,
    }
    (config.out / "dagger.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    (config.out / "dagger.md").write_text(format_dagger(report))
    return report


def _round_summary(path: Path, ticks: int) -> dict[str, Any]:
    import numpy as np

    from recorder.model import EventKind
    from recorder.reader import read_session

    arrays = read_session(path)
    takeovers = sum(1 for e in arrays.events if e.kind is EventKind.TAKEOVER)
    return {
        "path": path.name,
        "ticks": ticks,
        "intervention_ticks": int(np.sum(arrays.intervention)),
        "takeovers": takeovers,
    }


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def format_dagger(report: dict[str, Any]) -> str:
    experiments = report["experiments"]
    rounds = report["rounds"]
    lines = [
        "# One DAgger round: closed-loop errors before and after, per weighting",
        "",
        f"Weak policy: LSTM-RA on {report['demonstration']['seconds']:.0f} s of demonstrations. Round: "
        + ", ".join(
            f"{r['ticks'] / 50:.0f} s autonomous with {r['takeovers']} takeovers "
            f"({r['intervention_ticks'] / 50:.1f} s of corrections)"
            for r in rounds
        )
        + f". Means over simulation seeds {report['seeds']}; target distance "
        f"{report['target_distance_m']:.2f} m.",
        "",
        "| policy | " + " | ".join(f"{e}: angle MAE ° | {e}: distance MAE m" for e in experiments) + " |",
        "|---|" + "---|---|" * len(experiments),
    ]
    for label, figures in report["rows"].items():
        cells = []
        for e in experiments:
            cells += [_cell(figures[e]["angle_mae_deg"], 2), _cell(figures[e]["distance_mae_m"], 3)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


__all__ = ["DaggerConfig", "format_dagger", "run_dagger"]
