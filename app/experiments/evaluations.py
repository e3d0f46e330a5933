"""Closed-loop evaluations as tasks: one task per simulation seed, merged back into one result.

:func:`app.evaluation.runner.evaluate` drives one controller on one scenario over several seeds, one
after another. Every seed's run is independent (its own world, radios and noise from the seed, its own
session file), so a study hands each seed to its runner as a task of its own (``evaluate`` with that
one seed: the very call the serial path makes) and merges the finished ones in seed order: the same
runs, the same numbers, wherever they ran.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from app.evaluation.runner import EvaluateConfig, EvaluationResult, evaluate, resolve_radios, session_path
from app.experiments.runs import Task


def seed_tasks(config: EvaluateConfig, name: str) -> list[Task]:
    """One task per seed of ``config``, named ``"{name} seed {s}"``; each runs ``evaluate`` on one seed."""
    return [Task(f"{name} seed {seed}", evaluate, (replace(config, seeds=(seed,)),)) for seed in config.seeds]


def merge_seeds(config: EvaluateConfig, parts: Sequence[EvaluationResult]) -> EvaluationResult:
    """The per-seed results of :func:`seed_tasks` as one result of ``config`` (runs in seed order)."""
    if not parts:
        raise ValueError(f"no finished runs of {config.name} on {config.scenario} to merge")
    by_seed = {run.seed: run for part in parts for run in part.runs}
    runs = [by_seed[seed] for seed in config.seeds if seed in by_seed]
    first = parts[0]
    return replace(first, config=config, runs=runs)


def check_overwrite(config: EvaluateConfig) -> None:
    """Refuse (``FileExistsError``) before any task starts when a run's session exists and
    ``config.overwrite`` is off, as :func:`evaluate` would on its first seed."""
    if config.overwrite:
        return
    radios = resolve_radios(config)
    for seed in config.seeds:
        path = session_path(config, seed, radios)
        if path.exists():
            raise FileExistsError(f"{path} exists; pass --overwrite to replace the runs")


__all__ = ["check_overwrite", "merge_seeds", "seed_tasks"]
