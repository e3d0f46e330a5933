"""Closed-loop evaluation speed: a 10-minute simulated run with the LSTM policy driving, recorded to MCAP.

Run: ``python bench/bench_evaluate.py [--duration 600] [--checkpoint DIR] [--json]``

``followme evaluate`` runs a learned policy in the simulator through the real loop, safety layer and
recorder, so how fast it goes decides how many runs an evaluation can afford. This script:

1. builds a policy: records a 60 s demonstration (the synthetic demonstrator on ``random``, seed 0),
   trains an LSTM on it (inputs RA, 5 epochs: speed does not depend on how well it learned), saves and
   loads the checkpoint (or loads ``--checkpoint DIR``);
2. times ``run_simulation`` of ``--duration`` simulated seconds on ``random`` (seed 1) with the policy
   driving (``autonomous`` mode), recording the session to MCAP;
3. times the same run with the peers, in the same process: the hand-tuned ``baseline`` controller (no
   learned model) and the synthetic ``expert`` (the demonstrator playing the human);
4. replays the policy run's recorded observations through ``PolicyController.step`` alone (not paced,
   as in the simulated loop) to give the policy's own share: µs per step p50 / p99 and its part of the
   run's wall time.

Target: the policy run at least 60x faster than real time. ``--json`` prints one JSON object instead
of the tables. All files go to a temporary directory.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from app.simulate import ControllerName, SimulateConfig, SimulationResult, run_simulation
from recorder.model import Observation
from recorder.reader import read_session
from trainer.checkpoint import save_checkpoint
from trainer.config import TrainConfig
from trainer.policy import PolicyController
from trainer.train import train

TARGET_SPEEDUP = 60.0
DEMO_SECONDS = 60.0
TRAIN_EPOCHS = 5


def build_policy(folder: Path) -> tuple[PolicyController, Path, float]:
    """Record a demonstration, train an LSTM on it and load its checkpoint; returns the build seconds."""
    start = time.perf_counter()
    demo = folder / "demo.mcap"
    run_simulation(
        SimulateConfig(out=demo, scenario="random", controller="expert", duration_s=DEMO_SECONDS, seed=0)
    )
    result = train([demo], TrainConfig(model="lstm", inputs="RA", epochs=TRAIN_EPOCHS))
    checkpoint = save_checkpoint(result, folder / "lstm")
    return PolicyController.load(checkpoint), checkpoint, time.perf_counter() - start


def timed_run(
    folder: Path, controller: ControllerName, duration_s: float, policy: PolicyController | None = None
) -> SimulationResult:
    return run_simulation(
        SimulateConfig(
            out=folder / f"{controller}.mcap",
            scenario="random",
            controller=controller,
            policy=policy,
            policy_name="bench lstm" if policy is not None else "",
            duration_s=duration_s,
            seed=1,
        )
    )


def observations(path: Path) -> list[Observation]:
    arrays = read_session(path)
    return [arrays.tick(row).observation for row in range(len(arrays))]


def step_latency_us(policy: PolicyController, obs: list[Observation]) -> npt.NDArray[np.float64]:
    """Per-call latency of ``policy.step`` over ``obs`` in order, from a reset window."""
    policy.reset()
    out = np.empty(len(obs))
    clock = time.perf_counter
    for i, o in enumerate(obs):
        start = clock()
        policy.step(o)
        out[i] = clock() - start
    return out * 1e6


def run_row(label: str, result: SimulationResult) -> dict[str, Any]:
    return {
        "controller": label,
        "simulated_s": result.simulated_s,
        "wall_s": result.wall_s,
        "speedup": result.speedup,
        "target_met": result.speedup >= TARGET_SPEEDUP,
        "ticks": result.ticks,
        "mcap_bytes": result.bytes_written,
        "distance_mean_m": result.distance_mean_m,
    }


def measure(duration_s: float, checkpoint: Path | None) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if checkpoint is None:
            policy, used, build_s = build_policy(folder)
            source = f"trained here: {DEMO_SECONDS:.0f} s demonstration, LSTM RA, {TRAIN_EPOCHS} epochs"
        else:
            start = time.perf_counter()
            policy, used = PolicyController.load(checkpoint), checkpoint
            build_s = time.perf_counter() - start
            source = f"loaded from {checkpoint}"
        name = f"{policy.artifact.model.upper()} {policy.artifact.dataset.inputs}"
        label = f"policy ({name})"
        results = {
            label: timed_run(folder, "policy", duration_s, policy),
            "peer: baseline (hand-tuned)": timed_run(folder, "baseline", duration_s),
            "peer: expert (demonstrator)": timed_run(folder, "expert", duration_s),
        }
        policy_run = results[label]
        obs = observations(policy_run.path)
        latency = step_latency_us(policy, obs)
    step_total_s = float(latency.sum()) * 1e-6
    return {
        "duration_s": duration_s,
        "target_speedup": TARGET_SPEEDUP,
        "policy": {
            "model": policy.artifact.model,
            "inputs": policy.artifact.dataset.inputs,
            "window": policy.window,
            "source": source,
            "checkpoint": str(used) if checkpoint is not None else None,
            "build_s": build_s,
        },
        "runs": [run_row(run_label, result) for run_label, result in results.items()],
        "policy_step": {
            "label": f"PolicyController.step ({name})",
            "steps": len(latency),
            "p50_us": float(np.percentile(latency, 50)),
            "p99_us": float(np.percentile(latency, 99)),
            "max_us": float(latency.max()),
            "total_s": step_total_s,
            "share_of_policy_run_wall": step_total_s / policy_run.wall_s if policy_run.wall_s > 0 else None,
        },
    }


def print_tables(report: dict[str, Any]) -> None:
    duration = report["duration_s"]
    policy = report["policy"]
    print(
        f"## Closed-loop simulated run, {duration:.0f} s of the random scenario (seed 1), "
        "loop + safety + MCAP recording\n"
    )
    print(f"Policy: {policy['source']} (built in {policy['build_s']:.1f} s, not timed below).\n")
    print(f"| controller | simulated s | wall s | speedup (x real time) | target ≥ {TARGET_SPEEDUP:.0f}x |")
    print("|---|---|---|---|---|")
    for run in report["runs"]:
        met = "met" if run["target_met"] else "NOT met"
        print(
            f"| {run['controller']} | {run['simulated_s']:.1f} | {run['wall_s']:.2f} "
            f"| {run['speedup']:.0f}x | {met} |"
        )
    step = report["policy_step"]
    share = step["share_of_policy_run_wall"]
    print(f"\n## Policy step alone, over the policy run's {step['steps']} recorded observations\n")
    print("| step | p50 µs | p99 µs | max µs | total s | share of the policy run's wall time |")
    print("|---|---|---|---|---|---|")
    print(
        f"| {step['label']} | {step['p50_us']:.1f} | {step['p99_us']:.1f} "
        f"| {step['max_us']:.0f} | {step['total_s']:.2f} | "
        f"{f'{100 * share:.0f}%' if share is not None else 'n/a'} |"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--duration", type=float, default=600.0, help="simulated seconds per run")
    parser.add_argument("--checkpoint", type=Path, default=None, help="use this checkpoint directory")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    args = parser.parse_args(argv)
    if not args.duration > 0:
        parser.error("--duration must be positive")

    if args.json:
        with contextlib.redirect_stdout(sys.stderr):  # anything printed on the way keeps stdout clean
            report = measure(args.duration, args.checkpoint)
        print(json.dumps(report, allow_nan=False))
    else:
        print_tables(measure(args.duration, args.checkpoint))


if __name__ == "__main__":
    main()
