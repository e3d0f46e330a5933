"""Benchmark the session recorder: write and read throughput against rosbags, and the CPU cost at 50 Hz.

    python bench/bench_recorder.py [--ticks N] [--rt-seconds S] [--out DIR]

Both writers get the same ticks serialized by the same encoder into the same messages, so the
comparison is of the storage path: followme's ``SessionWriter`` (queue, writer thread,
``mcap.writer.Writer``, zstd by default, flush + fsync every 0.75 s) against ``rosbags.rosbag2.Writer``
with MCAP storage (in the caller's thread, uncompressed, 1 MiB chunks, no flush). Reading compares
``read_session`` (all topics into aligned arrays) with rosbags' ``Reader`` + ``deserialize_cdr`` of
every message of the same file.

The real-time part records ticks at 50 Hz for ``--rt-seconds`` and subtracts the CPU time of the same
loop without recording: what recording costs the loop process, as a share of one core.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2 import Reader, StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter

from recorder.model import TICK_PERIOD_S, Tick
from recorder.reader import read_session
from recorder.schemas import TOPICS, TickEncoder, typestore
from recorder.synthetic import synthetic_ticks
from recorder.writer import Compression, SessionWriter


@dataclass(frozen=True)
class Throughput:
    name: str
    messages: int
    seconds: float
    file_bytes: int

    @property
    def messages_per_s(self) -> float:
        return self.messages / self.seconds

    @property
    def mb_per_s(self) -> float:
        return self.file_bytes / 1e6 / self.seconds


@dataclass(frozen=True)
class RealtimeCpu:
    seconds: float
    ticks: int
    cpu_recording_s: float
    cpu_baseline_s: float
    write_p50_us: float
    write_p99_us: float
    max_queue_depth: int
    late_p99_recording_ms: float
    late_p99_baseline_ms: float
    """How late the loop woke for its ticks (p99), with and without a writer thread in the process."""

    @property
    def core_percent(self) -> float:
        return 100.0 * (self.cpu_recording_s - self.cpu_baseline_s) / self.seconds


def make_ticks(count: int, seed: int = 0) -> list[Tick]:
    return list(synthetic_ticks(count, seed=seed))


def bench_followme_write(ticks: Sequence[Tick], path: Path, compression: Compression = "zstd") -> Throughput:
    """Time from the first ``write`` until ``close`` returns (the queue drained, the summary written)."""
    start = time.perf_counter()
    writer = SessionWriter(path, {"session_name": "bench"}, compression=compression)
    for tick in ticks:
        writer.write(tick)
    stats = writer.close()
    elapsed = time.perf_counter() - start
    return Throughput(f"followme SessionWriter ({compression})", stats.messages, elapsed, stats.bytes)


def bench_rosbags_write(ticks: Sequence[Tick], folder: Path) -> Throughput:
    """rosbags' own rosbag2 writer (MCAP storage) on the same messages, encoded by the same encoder."""
    store, encoder, messages = typestore(), TickEncoder(), 0
    start = time.perf_counter()
    with RosbagsWriter(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {t.name: writer.add_connection(t.name, t.msgtype, typestore=store) for t in TOPICS}
        for tick in ticks:
            for topic, data in encoder.encode(tick):
                writer.write(connections[topic], tick.stamp_ns, data)
                messages += 1
    elapsed = time.perf_counter() - start
    size = sum(p.stat().st_size for p in folder.iterdir())
    return Throughput("rosbags.rosbag2.Writer (mcap, none)", messages, elapsed, size)


def bench_rosbags_objects_write(ticks: Sequence[Tick], folder: Path) -> Throughput:
    """What a rosbags user does end to end: message objects → ``serialize_cdr`` → rosbag2 ``Writer``.

    The message objects are built before the clock starts (decoded from the same CDR), so this times
    serialization + storage, the same work ``SessionWriter`` does from a ``Tick``.
    """
    store, encoder = typestore(), TickEncoder()
    spec = {t.name: t.msgtype for t in TOPICS}
    objects = [
        [(topic, store.deserialize_cdr(data, spec[topic])) for topic, data in encoder.encode(tick)]
        for tick in ticks
    ]
    messages = 0
    start = time.perf_counter()
    with RosbagsWriter(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {t.name: writer.add_connection(t.name, t.msgtype, typestore=store) for t in TOPICS}
        for tick, tick_objects in zip(ticks, objects, strict=True):
            for topic, msg in tick_objects:
                writer.write(connections[topic], tick.stamp_ns, bytes(store.serialize_cdr(msg, spec[topic])))
                messages += 1
    elapsed = time.perf_counter() - start
    size = sum(p.stat().st_size for p in folder.iterdir())
    return Throughput("rosbags serialize_cdr + rosbag2.Writer", messages, elapsed, size)


def bench_read_followme(path: Path, messages: int) -> Throughput:
    start = time.perf_counter()
    arrays = read_session(path)
    elapsed = time.perf_counter() - start
    assert len(arrays) > 0
    return Throughput("followme read_session (arrays)", messages, elapsed, path.stat().st_size)


def bench_read_rosbags(path: Path) -> Throughput:
    store, messages = typestore(), 0
    start = time.perf_counter()
    with Reader(path) as reader:
        for connection, _, raw in reader.messages():
            store.deserialize_cdr(raw, connection.msgtype)
            messages += 1
    elapsed = time.perf_counter() - start
    return Throughput("rosbags Reader + deserialize_cdr", messages, elapsed, path.stat().st_size)


def calibrate(count: int = 20_000) -> float:
    """Messages/s of rosbags' serialize_cdr on one reused TwistStamped: how fast this machine is now.

    This project's VMs vary by 2-3x over minutes; compare figures only within one run.
    """
    store = typestore()
    raw = dict(TickEncoder().encode(next(iter(synthetic_ticks(1)))))["/cmd_vel/applied"]
    twist = store.deserialize_cdr(raw, "geometry_msgs/msg/TwistStamped")
    start = time.process_time()
    for _ in range(count):
        store.serialize_cdr(twist, "geometry_msgs/msg/TwistStamped")
    return count / (time.process_time() - start)


@dataclass
class _Paced:
    wall_s: float
    cpu_s: float
    write_s: list[float]
    late_s: list[float]
    max_depth: int


def _paced_loop(ticks: Sequence[Tick], writer: SessionWriter | None) -> _Paced:
    """Run the ticks at 50 Hz real time, writing each to ``writer`` (if any), and time it."""
    latencies: list[float] = []
    late: list[float] = []
    depth = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for k, tick in enumerate(ticks):
        deadline = wall0 + k * TICK_PERIOD_S
        delay = deadline - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        late.append(time.perf_counter() - deadline)
        if writer is not None:
            t = time.perf_counter()
            writer.write(tick)
            latencies.append(time.perf_counter() - t)
            depth = max(depth, writer.queue_depth)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return _Paced(wall, cpu, latencies, late, depth)


def bench_realtime_cpu(seconds: float, path: Path, flush_interval_s: float = 0.75) -> RealtimeCpu:
    """CPU share of recording at 50 Hz: (CPU with recording − CPU of the bare loop) / wall time."""
    ticks = make_ticks(int(seconds / TICK_PERIOD_S), seed=1)
    base = _paced_loop(ticks, None)
    writer = SessionWriter(path, {"session_name": "bench-rt"}, flush_interval_s=flush_interval_s)
    rec = _paced_loop(ticks, writer)
    writer.close()  # the one-off summary at close is not part of the steady-state share
    return RealtimeCpu(
        seconds=rec.wall_s,
        ticks=len(ticks),
        cpu_recording_s=rec.cpu_s,
        cpu_baseline_s=base.cpu_s,
        write_p50_us=1e6 * statistics.median(rec.write_s),
        write_p99_us=1e6 * _p99(rec.write_s),
        max_queue_depth=rec.max_depth,
        late_p99_recording_ms=1e3 * _p99(rec.late_s),
        late_p99_baseline_ms=1e3 * _p99(base.late_s),
    )


def _p99(values: Sequence[float]) -> float:
    ordered = sorted(values)
    return ordered[int(0.99 * (len(ordered) - 1))]


def _table(rows: Sequence[Throughput]) -> str:
    lines = [
        f"| {'':38} | {'messages':>9} | {'seconds':>7} | {'msg/s':>9} | {'MB/s':>6} | {'file MB':>7} |",
        f"|{'-' * 40}|{'-' * 11}|{'-' * 9}|{'-' * 11}|{'-' * 8}|{'-' * 9}|",
    ]
    for r in rows:
        lines.append(
            f"| {r.name:38} | {r.messages:>9} | {r.seconds:>7.2f} | {r.messages_per_s:>9.0f} "
            f"| {r.mb_per_s:>6.1f} | {r.file_bytes / 1e6:>7.2f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--ticks", type=int, default=20_000, help="ticks for the throughput runs")
    parser.add_argument("--rt-seconds", type=float, default=10.0, help="length of each 50 Hz run (0: skip)")
    parser.add_argument("--flush-interval", type=float, default=0.75, help="SessionWriter flush_interval_s")
    parser.add_argument("--out", type=Path, default=None, help="keep the files here (default: a temp dir)")
    args = parser.parse_args(argv)

    folder = args.out or Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("followme.mcap", "followme-none.mcap", "rt.mcap"):
        (folder / name).unlink(missing_ok=True)
    shutil.rmtree(folder / "rosbags", ignore_errors=True)
    shutil.rmtree(folder / "rosbags-objects", ignore_errors=True)
    try:
        print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs; {args.ticks} ticks", flush=True)
        ticks = make_ticks(args.ticks)
        print(f"machine speed: {calibrate():,.0f} TwistStamped serialize_cdr/s (MEASURED.md: ~190k)")
        writes = [
            bench_followme_write(ticks, folder / "followme.mcap"),
            bench_followme_write(ticks, folder / "followme-none.mcap", compression="none"),
            bench_rosbags_write(ticks, folder / "rosbags"),
            bench_rosbags_objects_write(ticks, folder / "rosbags-objects"),
        ]
        print(
            "\nWriting the same ticks (rows 1-3: storage of the same CDR bytes; row 4: a rosbags user's "
            "serialize + store, the work SessionWriter does from a Tick):\n" + _table(writes),
            flush=True,
        )
        reads = [
            bench_read_followme(folder / "followme.mcap", writes[0].messages),
            bench_read_rosbags(folder / "followme.mcap"),
        ]
        print("\nReading the followme file (zstd):\n" + _table(reads), flush=True)
        if args.rt_seconds > 0:
            rt = bench_realtime_cpu(args.rt_seconds, folder / "rt.mcap", args.flush_interval)
            print(
                f"\nRecording at 50 Hz for {rt.seconds:.1f} s ({rt.ticks} ticks, flush every "
                f"{args.flush_interval} s): "
                f"CPU {rt.cpu_recording_s:.3f} s vs {rt.cpu_baseline_s:.3f} s without recording "
                f"-> {rt.core_percent:.2f} % of one core (target <= 1 %)\n"
                f"write() on the loop thread: p50 {rt.write_p50_us:.1f} us, p99 {rt.write_p99_us:.1f} us; "
                f"max queue depth {rt.max_queue_depth}\n"
                f"loop wake-up lateness p99: {rt.late_p99_recording_ms:.2f} ms recording, "
                f"{rt.late_p99_baseline_ms:.2f} ms without"
            )
    finally:
        if args.out is None:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
