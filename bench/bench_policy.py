"""Policy step latency at 50 Hz, per model, against re-running torch's LSTM over the full window.

Run: ``python bench/bench_policy.py [--steps 3000]``

Trains a small MLP, LSTM and SVM on a simulated demonstration (latency does not depend on how well
they learned), then times ``PolicyController.step`` on the observations of a recorded session:

* alone, and
* while the 50 Hz real-time loop (simulator, baseline controller, safety) records to MCAP on another
  thread of the same process, as it will in the field (the UI thread is not part of this run yet).

The peer is the plain approach: a torch ``nn.LSTM(4, 32)`` + linear head run over the whole 100-tick
window on every tick, with one torch thread and with torch's default (2 here). Target: LSTM step p99
≤ 0.5 ms while the loop and recorder run.
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from app.core.clock import RealTimeClock
from app.core.controllers.baseline import BaselineController
from app.core.loop import ControlLoop
from app.sim.world import SimBase, SimConfig, SimUwbSource, SimWorld
from app.simulate import SimulateConfig, run_simulation
from recorder.model import Mode, Observation
from recorder.reader import read_session
from recorder.writer import SessionWriter
from trainer.checkpoint import save_checkpoint
from trainer.config import TrainConfig
from trainer.policies import ModelName
from trainer.policy import PolicyController
from trainer.train import train


def observations(path: Path) -> list[Observation]:
    arrays = read_session(path)
    return [arrays.tick(row).observation for row in range(len(arrays))]


def time_steps(step: Callable[[Observation], object], obs: list[Observation], steps: int) -> np.ndarray:
    """Per-call latency in µs, paced at 50 Hz so caches cool down as they do in the loop."""
    out = np.empty(steps)
    for i in range(steps):
        o = obs[i % len(obs)]
        start = time.perf_counter()
        step(o)
        out[i] = (time.perf_counter() - start) * 1e6
        time.sleep(0.0005)
    return out


class BackgroundLoop:
    """The real-time loop recording to MCAP on its own thread, for the "under load" column."""

    def __init__(self, folder: Path) -> None:
        world = SimWorld(SimConfig(scenario="random", seed=1, duration_s=3600.0))
        self.loop = ControlLoop(
            clock=RealTimeClock(),
            uwb=SimUwbSource(world),
            base=SimBase(world),
            baseline=BaselineController(),
            ground_truth=world,
            mode=Mode.BASELINE,
        )
        self.writer = SessionWriter(folder / "background.mcap", {"session_name": "bench background"})
        self.loop.add_sink_now(self.writer)
        self.thread = threading.Thread(target=self.loop.run, daemon=True)

    def __enter__(self) -> BackgroundLoop:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.loop.stop()
        self.thread.join()
        self.writer.close()


def torch_full_window(threads: int) -> Callable[[Observation], object]:
    import torch

    torch.set_num_threads(threads)
    lstm, head = torch.nn.LSTM(4, 32, batch_first=True), torch.nn.Linear(32, 2)
    window = np.zeros((1, 100, 4), np.float32)

    def step(o: Observation) -> object:
        window[0, :-1] = window[0, 1:]
        window[0, -1] = (o.r1, o.r2, o.a1, o.a2)
        with torch.no_grad():
            out, _ = lstm(torch.from_numpy(np.nan_to_num(window)))
            return head(out[:, -1]).numpy()

    return step


def row(label: str, alone: np.ndarray, loaded: np.ndarray) -> str:
    def p(a: np.ndarray, q: float) -> str:
        return f"{np.percentile(a, q):.0f}"

    return f"| {label} | {p(alone, 50)} | {p(alone, 99)} | {p(loaded, 50)} | {p(loaded, 99)} |"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        demo = folder / "demo.mcap"
        run_simulation(
            SimulateConfig(out=demo, scenario="random", controller="expert", duration_s=60, seed=0)
        )
        obs = observations(demo)
        candidates: list[tuple[str, Callable[[Observation], object]]] = []
        models: tuple[ModelName, ...] = ("mlp", "lstm", "svm")
        for model in models:
            result = train([demo], TrainConfig(model=model, inputs="RA", epochs=2))
            policy = PolicyController.load(save_checkpoint(result, folder / model))
            candidates.append((f"PolicyController {model.upper()} RA", policy.step))
        candidates.append(("peer: torch LSTM full window, 1 thread", torch_full_window(1)))
        candidates.append(("peer: torch LSTM full window, 2 threads", torch_full_window(2)))

        alone = {label: time_steps(step, obs, args.steps) for label, step in candidates}
        with BackgroundLoop(folder):
            loaded = {label: time_steps(step, obs, args.steps) for label, step in candidates}

    print(f"## Policy step latency, µs ({args.steps} steps each, paced)\n")
    print("| step | p50 alone | p99 alone | p50 with loop + recorder | p99 with loop + recorder |")
    print("|---|---|---|---|---|")
    for label, _ in candidates:
        print(row(label, alone[label], loaded[label]))


if __name__ == "__main__":
    main()
