"""A 30-run study one after another and on a 2-CPU local Ray: the speed-up, the same numbers, Ray's cost.

Run: ``python -m bench.bench_ray [--seeds 5] [--cpus 2] [--json]`` (on an otherwise idle machine)

The study: the baseline and the demonstrator each drive the paper's demonstration course (``random``,
110 s, a new path per seed) over 15 simulation seeds: 30 closed-loop runs of about half a second each
here, each recorded as a session and measured, without figures. Every run is one task of
:mod:`app.experiments.runs` (``evaluate`` on one seed, as ``followme evaluate --ray`` runs it).

1. the peer: the 30 tasks with :class:`~app.experiments.runs.SerialRunner`, in this process;
2. the same 30 tasks with :class:`~app.experiments.ray_runs.RayRunner` on a local Ray of ``--cpus``
   CPUs (one task per CPU): ``ray.init`` (start-up), init to the first task running (a worker
   process starting and importing followme), the tasks' wall time, ``ray.shutdown``;
3. checks that every run's metrics are the serial run's, bit for bit.

Target: on 2 CPUs the 30 tasks, from the first one running to the last one done, at least 1.7x faster
than serial. Ray's start-up (init, then a worker starting) and shutdown are reported apart, and the
speed-up with them counted too: what a user waits for on a study this short.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.evaluation.runner import EvaluateConfig, EvaluationResult, evaluate
from app.experiments.runs import RunnerSettings, SerialRunner, Task

TARGET_SPEEDUP = 1.7
CONTROLLERS = ("baseline", "expert")
COURSE = "random"


def timed_evaluate(config: EvaluateConfig) -> tuple[float, float, dict[str, Any]]:
    """One run: its start and end (wall clock, comparable across processes) and its metrics."""
    started = time.time()
    result: EvaluationResult = evaluate(config)
    return started, time.time(), result.runs[0].metrics.as_dict()


def study(out: Path, seeds: int, duration_s: float | None = None) -> list[Task]:
    tasks = []
    for controller in CONTROLLERS:
        for seed in range(seeds):
            config = EvaluateConfig(
                controller=controller,
                scenario=COURSE,
                out=out,
                seeds=(seed,),
                figures=False,
                overwrite=True,
                duration_s=duration_s,
            )
            tasks.append(Task(f"{controller} on {COURSE} seed {seed}", timed_evaluate, (config,)))
    return tasks


def _relocated(tasks: list[Task], out: Path) -> list[Task]:
    return [replace(t, args=(replace(t.args[0], out=out),)) for t in tasks]


def measure(seeds: int, cpus: int, duration_s: float | None = None) -> dict[str, Any]:
    from app.experiments.ray_runs import RayRunner

    with tempfile.TemporaryDirectory(prefix="bench-ray-") as tmp:
        tasks = study(Path(tmp) / "serial", seeds, duration_s)
        t0 = time.perf_counter()
        with SerialRunner() as serial_runner:
            serial = serial_runner.run("serial", tasks)
        serial_s = time.perf_counter() - t0

        on_ray = _relocated(tasks, Path(tmp) / "ray")
        t_init = time.time()
        runner = RayRunner(RunnerSettings(ray="auto", cpus=cpus))
        t_ready = time.time()
        ray_results = runner.run("ray", on_ray)
        t_done = time.time()
        runner.close()
        t_closed = time.time()
        failures = [f.as_dict() for f in runner.failures + serial_runner.failures]

    first_start = min(start for start, _, _ in ray_results.values())
    same = (
        all(serial[name][2] == ray_results[name][2] for name in serial)
        and serial.keys() == ray_results.keys()
    )
    tasks_s = t_done - first_start
    per_run = sorted(end - start for start, end, _ in serial.values())
    return {
        "runs": len(tasks),
        "cpus": cpus,
        "serial_s": serial_s,
        "serial_run_median_s": per_run[len(per_run) // 2],
        "ray_init_s": t_ready - t_init,
        "ray_first_task_after_init_s": first_start - t_ready,
        "ray_tasks_s": tasks_s,
        "ray_shutdown_s": t_closed - t_done,
        "ray_total_s": t_closed - t_init,
        "speedup_tasks": serial_s / tasks_s,
        "speedup_total": serial_s / (t_closed - t_init),
        "same_numbers": same,
        "failures": failures,
        "target_speedup": TARGET_SPEEDUP,
    }


def table(r: dict[str, Any]) -> str:
    rows = [
        (
            f"serial (this process), {r['runs']} runs",
            f"{r['serial_s']:.2f} s",
            f"median run {r['serial_run_median_s']:.2f} s",
        ),
        (f"Ray, {r['cpus']} CPUs: ray.init (start-up)", f"{r['ray_init_s']:.2f} s", ""),
        (
            "Ray: init to the first task running",
            f"{r['ray_first_task_after_init_s']:.2f} s",
            "worker start, imports",
        ),
        (
            f"Ray: the {r['runs']} tasks, first running to last done",
            f"{r['ray_tasks_s']:.2f} s",
            f"speed-up {r['speedup_tasks']:.2f}x",
        ),
        ("Ray: ray.shutdown", f"{r['ray_shutdown_s']:.2f} s", ""),
        ("Ray: init to shutdown", f"{r['ray_total_s']:.2f} s", f"speed-up {r['speedup_total']:.2f}x"),
    ]
    lines = ["| step | wall | note |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    verdict = "met" if r["speedup_tasks"] >= TARGET_SPEEDUP else "NOT met"
    lines += [
        "",
        f"same numbers as serial, every run: {r['same_numbers']}; failures: {len(r['failures'])}",
        f"target: tasks >= {TARGET_SPEEDUP}x faster than serial: {verdict}",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=15, help="simulation seeds per controller")
    parser.add_argument("--cpus", type=int, default=2, help="the local Ray's CPUs")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="SECONDS",
        help="each run's length (default: the course's)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = measure(args.seeds, args.cpus, args.duration)
    if args.json:
        print(json.dumps(result))
    else:
        print(table(result))
    return 0 if result["same_numbers"] and not result["failures"] else 1


if __name__ == "__main__":
    sys.exit(main())
