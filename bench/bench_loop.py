"""Loop benchmarks: 50 Hz real-time jitter while recording, and simulated speed.

Run: ``python bench/bench_loop.py [--seconds 20] [--sim-seconds 600]``

1. **Jitter**: the real loop (simulator, baseline controller, safety) at 50 Hz wall time for N seconds,
   without recording and then with the MCAP recorder attached; p50 / p99 / max tick lateness and the
   process's CPU share for each. Targets: p99 ≤ 2 ms, and lateness the same with and without recording
   (chunk closing and flushing happen on the writer thread, never on the loop thread).
2. **Simulated speed**: simulated seconds per wall second with the baseline controller, for the world
   alone (sensor + controller, no loop), the loop without recording and the loop recording. Target:
   ≥ 200x while recording.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from app.core.clock import Clock, RealTimeClock, SimulatedClock
from app.core.controllers.baseline import BaselineController
from app.core.loop import ControlLoop, LoopStats
from app.sim.world import SimBase, SimConfig, SimUwbSource, SimWorld
from recorder.model import TICK_PERIOD_S, Mode
from recorder.writer import SessionWriter


def _loop(clock: Clock, seconds: float, seed: int = 0) -> ControlLoop:
    world = SimWorld(SimConfig(scenario="random", seed=seed, duration_s=seconds))
    return ControlLoop(
        clock=clock,
        uwb=SimUwbSource(world),
        base=SimBase(world),
        baseline=BaselineController(),
        ground_truth=world,
        mode=Mode.BASELINE,
    )


def run_loop(clock: Clock, seconds: float, record_to: Path | None) -> tuple[LoopStats, float, float]:
    """Run the loop; returns its stats, wall seconds and CPU seconds (all threads of this process)."""
    loop = _loop(clock, seconds)
    writer = SessionWriter(record_to, {"session_name": "bench"}) if record_to is not None else None
    if writer is not None:
        loop.add_sink_now(writer)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    stats = loop.run(duration_s=seconds)
    if writer is not None:
        writer.close()
    return stats, time.perf_counter() - wall0, time.process_time() - cpu0


def world_alone(seconds: float) -> float:
    """Wall seconds to step sensor + baseline + world for ``seconds`` of simulated time, no loop."""
    world = SimWorld(SimConfig(scenario="random", seed=0, duration_s=seconds))
    controller = BaselineController()
    source, base = SimUwbSource(world), SimBase(world)
    ticks = round(seconds / TICK_PERIOD_S)
    start = time.perf_counter()
    for i in range(ticks):
        now = i * TICK_PERIOD_S
        base.apply(controller.step(source.read(now)), now)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=20.0, help="real-time run length for jitter")
    parser.add_argument("--sim-seconds", type=float, default=600.0, help="simulated length for speed")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        print(f"## 50 Hz real-time loop, {args.seconds:.0f} s each (simulator + baseline + safety)\n")
        print("| run | ticks | skipped | lateness p50 ms | p99 ms | max ms | CPU % of a core |")
        print("|---|---|---|---|---|---|---|")
        for label, target in (("without recording", None), ("recording to MCAP", out / "rt.mcap")):
            stats, wall, cpu = run_loop(RealTimeClock(), args.seconds, target)
            late = stats.lateness_ms()
            print(
                f"| {label} | {stats.ticks} | {stats.skipped} | {late['p50']:.3f} | {late['p99']:.3f} "
                f"| {late['max']:.3f} | {100 * cpu / wall:.2f} |"
            )

        print(f"\n## Simulated speed, {args.sim_seconds:.0f} s of the random scenario, baseline controller\n")
        print("| run | wall s | simulated s per wall s |")
        print("|---|---|---|")
        wall = world_alone(args.sim_seconds)
        print(f"| world + sensor + controller alone (peer) | {wall:.2f} | {args.sim_seconds / wall:.0f}x |")
        for label, target in (("loop, no recording", None), ("loop, recording to MCAP", out / "sim.mcap")):
            _, wall, _ = run_loop(SimulatedClock(), args.sim_seconds, target)
            print(f"| {label} | {wall:.2f} | {args.sim_seconds / wall:.0f}x |")


if __name__ == "__main__":
    main()
