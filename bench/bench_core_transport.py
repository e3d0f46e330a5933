"""How the core and the UI process talk: the transports measured side by side, in the same run.

Run: ``python -m bench.bench_core_transport [--ticks 3000]``

Two directions, two needs (``app.core``, issue 16):

1. **Ticks, core → UI**, 50 a second: the cost on the core's loop thread of publishing one tick
   (what the loop pays), and what happens when the UI stops reading (it must never back up into the
   core). Candidates: the shared-memory ring (``app.core.tick_ring``, what the core uses), a
   ``SOCK_SEQPACKET`` socket with non-blocking sends, a ``multiprocessing.Pipe``, and pyzmq ``PUB``
   when it is installed (it is not a dependency).
2. **Commands, UI → core** (teleop holds, e-stop): the one-way latency from the UI's send to the
   core's receipt, paced at 50 Hz like a browser's commands (not back to back: a real command finds
   the receiver asleep). Candidates: the ``SOCK_SEQPACKET`` socket (what the core uses), a
   ``multiprocessing.Pipe``, pyzmq ``PAIR``.

Every figure is measured in this run, on this machine, with the same 204-byte packed tick and the same
JSON command as the product sends.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import multiprocessing
import os
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.core import messages as m
from app.core.tick_ring import _PAYLOAD, DEFAULT_CAPACITY, TickRingReader, TickRingWriter, _pack
from recorder.model import Command, Mode, Observation, Tick, UwbReading


def sample_tick(index: int) -> Tick:
    radio = UwbReading(2.0, 0.1, True, True, 0.01, index)
    return Tick(
        index=index,
        stamp_ns=1_000_000_000 + index * 20_000_000,
        mode=Mode.SHADOW,
        observation=Observation((radio, radio), 1_000_000_000 + index * 20_000_000),
        applied=Command(0.5, 0.1),
        human=Command(0.5, 0.1),
        controller=Command(0.45, 0.12),
    )


def _us(values: list[float]) -> str:
    a = np.asarray(values) * 1e6
    return f"{np.percentile(a, 50):7.1f} | {np.percentile(a, 99):7.1f} | {a.max():7.1f}"


def publish_costs(ticks: int) -> list[tuple[str, list[float], str]]:
    """Per-tick publish cost on the sender, paced at 50 Hz, with nobody reading (a hung UI)."""
    rows: list[tuple[str, list[float], str]] = []
    ticks_list = [sample_tick(i) for i in range(ticks)]

    def paced(send: Any) -> tuple[list[float], int]:
        """Each send packs its tick too (the ring packs into shared memory, the others into bytes)."""
        costs, dropped = [], 0
        for tick in ticks_list:
            time.sleep(0.0005)  # a short sleep: the sender wakes cold, as the loop does each tick
            start = time.perf_counter()
            if not send(tick):
                dropped += 1
            costs.append(time.perf_counter() - start)
        return costs, dropped

    def packed(tick: Tick) -> bytes:
        return _PAYLOAD.pack(*_pack(tick))

    with tempfile.TemporaryDirectory() as tmp:
        writer = TickRingWriter(Path(tmp) / "bench.ring")
        reader = TickRingReader(writer.path)

        def ring(tick: Tick) -> bool:
            writer.on_tick(tick)
            return True

        costs, _ = paced(ring)
        reader.read_new()
        rows.append(
            (
                "shared-memory ring (app.core.tick_ring)",
                costs,
                f"never blocks; a stalled reader loses the oldest beyond {DEFAULT_CAPACITY} ticks "
                f"({reader.missed} here) and knows how many",
            )
        )
        reader.close()
        writer.close()

    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)

    def seqpacket(tick: Tick) -> bool:
        try:
            a.send(packed(tick), socket.MSG_DONTWAIT)
            return True
        except BlockingIOError:
            return False

    costs, dropped = paced(seqpacket)
    rows.append(
        ("SOCK_SEQPACKET, non-blocking send", costs, f"{dropped} of {ticks} dropped once the buffer filled")
    )
    a.close()
    b.close()

    sender, receiver = multiprocessing.Pipe()
    os.set_blocking(sender.fileno(), False)

    def pipe(tick: Tick) -> bool:
        try:
            sender.send_bytes(packed(tick))
            return True
        except BlockingIOError:
            return False

    costs, dropped = paced(pipe)
    rows.append(
        (
            "multiprocessing.Pipe, non-blocking",
            costs,
            f"{dropped} of {ticks} failed once full; a partial write corrupts the stream",
        )
    )
    sender.close()
    receiver.close()

    with contextlib.suppress(ImportError):
        zmq = importlib.import_module("zmq")
        context = zmq.Context()
        pub = context.socket(zmq.PUB)
        pub.setsockopt(zmq.SNDHWM, 1000)
        endpoint = f"ipc://{tempfile.gettempdir()}/followme-bench-{os.getpid()}"
        pub.bind(endpoint)
        sub = context.socket(zmq.SUB)
        sub.connect(endpoint)
        sub.setsockopt(zmq.SUBSCRIBE, b"")
        time.sleep(0.2)
        costs, dropped = paced(lambda tick: pub.send(packed(tick), zmq.NOBLOCK) is None)
        rows.append(("pyzmq PUB (ipc)", costs, "drops silently at its high-water mark"))
        pub.close(0)
        sub.close(0)
        context.term()
    return rows


def _receiver(kind: str, address: Any, count: int, out: Any) -> None:
    """The core's side: receive ``count`` commands, note the receipt time of each."""
    received = []
    if kind == "seqpacket":
        conn = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        conn.connect(address)
        for _ in range(count):
            conn.recv(m.MAX_MESSAGE_BYTES)
            received.append(time.monotonic())
    elif kind == "pipe":
        for _ in range(count):
            address.recv_bytes()
            received.append(time.monotonic())
    else:
        zmq = importlib.import_module("zmq")
        context = zmq.Context()
        pair = context.socket(zmq.PAIR)
        pair.connect(address)
        for _ in range(count):
            pair.recv()
            received.append(time.monotonic())
        pair.close(0)
        context.term()
    out.send(received)


def command_latencies(count: int) -> list[tuple[str, list[float]]]:
    """One-way UI -> core latency (``CLOCK_MONOTONIC`` is shared between processes), paced at 50 Hz."""
    ctx = multiprocessing.get_context("spawn")
    payload = m.encode(m.Hold(held=True, v=0.5, omega=0.1, received_mono=1.0, seq=1, driver="bench"))
    rows = []
    kinds = ["seqpacket", "pipe"]
    if importlib.util.find_spec("zmq") is not None:
        kinds.append("zmq")
    for kind in kinds:
        results_recv, results_send = ctx.Pipe(duplex=False)
        zmq_context = None
        send: Any
        if kind == "seqpacket":
            listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            address: Any = f"\0followme-bench-{os.getpid()}"
            listener.bind(address)
            listener.listen(1)
            child = ctx.Process(target=_receiver, args=(kind, address, count, results_send))
            child.start()
            conn, _ = listener.accept()
            send = conn.send
        elif kind == "pipe":
            there, here = ctx.Pipe(duplex=False)
            child = ctx.Process(target=_receiver, args=(kind, there, count, results_send))
            child.start()
            send = here.send_bytes
        else:
            zmq = importlib.import_module("zmq")
            zmq_context = zmq.Context()
            pair = zmq_context.socket(zmq.PAIR)
            address = f"ipc://{tempfile.gettempdir()}/followme-bench-cmd-{os.getpid()}"
            pair.bind(address)
            child = ctx.Process(target=_receiver, args=(kind, address, count, results_send))
            child.start()
            send = pair.send
        time.sleep(0.5)
        sent = []
        for _ in range(count):
            time.sleep(0.02)
            sent.append(time.monotonic())
            send(payload)
        received = results_recv.recv()
        child.join()
        if kind == "seqpacket":
            conn.close()
            listener.close()
        if zmq_context is not None:
            pair.close(0)
            zmq_context.term()
        label = {
            "seqpacket": "SOCK_SEQPACKET (app.core.server)",
            "pipe": "multiprocessing.Pipe",
            "zmq": "pyzmq PAIR (ipc)",
        }[kind]
        rows.append((label, [r - s for r, s in zip(received, sent, strict=True)]))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--commands", type=int, default=500)
    args = parser.parse_args()
    print(f"\n## Publishing one tick, core side, nobody reading ({args.ticks} ticks, µs)\n")
    print("| transport | p50 | p99 | max | when the UI stops reading |\n|---|---|---|---|---|")
    for name, costs, note in publish_costs(args.ticks):
        print(f"| {name} | {_us(costs)} | {note} |")
    print(f"\n## A command, UI → core, one way, paced at 50 Hz ({args.commands} commands, µs)\n")
    print("| transport | p50 | p99 | max |\n|---|---|---|---|")
    for name, latencies in command_latencies(args.commands):
        print(f"| {name} | {_us(latencies)} |")


if __name__ == "__main__":
    main()
