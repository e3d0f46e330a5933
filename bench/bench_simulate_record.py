"""Simulating and recording at once: how much the recorder slows a simulated run, against rosbags.

Run: ``python -m bench.bench_simulate_record [--minutes 10] [--repeats 3]``

Closed-loop evaluation, the robustness study and ``followme simulate`` run the loop on a simulated
clock as fast as it goes and record every tick. The figure (issue 16's goal, ≤ 3.0): the time of
``run_simulation`` (the demonstrator driving ``random``, recorded) divided by the time
``rosbags.rosbag2.Writer`` takes to store the same bytes (every message of the file that run wrote,
read back raw and written with the same topics and stamps). Also shown: the same run with nothing
recorded (the loop and the simulator alone), so what recording adds is visible, and the run with the
writer in a process of its own (``SimulateConfig.writer_process``), which moves serialization,
compression and the disk off the loop's interpreter.

Each figure is the median of ``--repeats`` runs, all in this run, on this machine.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter

from app.core.clock import SimulatedClock
from app.core.loop import ControlLoop
from app.core.operators import ScriptedOperator
from app.core.safety import SafetyLayer
from app.sim.demonstrator import Demonstrator, DemonstratorConfig
from app.sim.world import SimBase, SimConfig, SimUwbSource, SimWorld
from app.simulate import SimulateConfig, run_simulation
from recorder.model import Mode
from recorder.schemas import TOPICS, typestore


def simulate_only(minutes: float) -> float:
    """The loop and the simulator, the demonstrator driving, nothing recorded."""
    config = SimConfig(scenario="random", seed=0, duration_s=minutes * 60)
    world = SimWorld(config)
    loop = ControlLoop(
        clock=SimulatedClock(),
        uwb=SimUwbSource(world),
        base=SimBase(world),
        human=ScriptedOperator(Demonstrator(DemonstratorConfig(), config.radios)),
        ground_truth=world,
        safety=SafetyLayer(),
        mode=Mode.MANUAL,
    )
    start = time.perf_counter()
    loop.run(duration_s=minutes * 60)
    return time.perf_counter() - start


def simulate_and_record(minutes: float, out: Path, writer_process: bool) -> float:
    config = SimulateConfig(
        out=out,
        scenario="random",
        controller="expert",
        duration_s=minutes * 60,
        seed=0,
        disturbance=None,
        writer_process=writer_process,
    )
    start = time.perf_counter()
    run_simulation(config)
    return time.perf_counter() - start


def rosbags_store(session: Path, folder: Path) -> tuple[float, int]:
    """rosbags' writer storing every message of ``session``, bytes read back beforehand."""
    with open(session, "rb") as f:
        reader = make_reader(f)
        messages = [
            (channel.topic, message.log_time, message.data) for _, channel, message in reader.iter_messages()
        ]
    store = typestore()
    start = time.perf_counter()
    with RosbagsWriter(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {t.name: writer.add_connection(t.name, t.msgtype, typestore=store) for t in TOPICS}
        for topic, stamp, data in messages:
            writer.write(connections[topic], stamp, data)
    return time.perf_counter() - start, len(messages)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    minutes = args.minutes
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        alone, thread, process, rosbags = [], [], [], []
        messages = 0
        for k in range(args.repeats):
            alone.append(simulate_only(minutes))
            session = root / f"thread-{k}.mcap"
            thread.append(simulate_and_record(minutes, session, writer_process=False))
            process.append(simulate_and_record(minutes, root / f"process-{k}.mcap", writer_process=True))
            seconds, messages = rosbags_store(session, root / f"rosbags-{k}")
            rosbags.append(seconds)
            shutil.rmtree(root / f"rosbags-{k}")
        peer = statistics.median(rosbags)
        print(
            f"\n## Simulating {minutes:.0f} min of `random`, the demonstrator driving "
            f"(median of {args.repeats})\n"
        )
        print(
            "| run | seconds | × real time | ratio to rosbags' writer on the same bytes |\n|---|---|---|---|"
        )
        for name, values in (
            ("loop + simulator, nothing recorded", alone),
            ("simulate + record, writer thread (in the loop's process)", thread),
            ("simulate + record, writer process", process),
            (f"peer: rosbags.rosbag2.Writer storing the same {messages:,} messages", rosbags),
        ):
            seconds = statistics.median(values)
            print(f"| {name} | {seconds:.2f} | {minutes * 60 / seconds:.0f}× | {seconds / peer:.2f} |")


if __name__ == "__main__":
    main()
