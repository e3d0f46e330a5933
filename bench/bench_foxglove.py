"""What a live Foxglove view costs the chair: loop lateness with and without a connected client.

Each row is the chair as ``followme demo`` runs it (the core in its own process, the UI attached,
recording), for ``--seconds`` each, in interleaved rounds so that the machine's slow phases fall on
every variant alike:

- **peer**: no Foxglove server;
- the Foxglove server running (``--foxglove``), nobody connected;
- the server with a client connected and subscribed to every topic (the session's, the scene, the
  transforms, the leader's offset), reading as fast as they come.

Lateness is read from the recorded session (every tick's own lateness; skipped ticks are gaps in the
stamps), so it is what a session shows, not what the UI believes. The client's receive rate shows it
really got the stream. Run on a quiet machine: ``python -m bench.bench_foxglove [--seconds 40]
[--rounds 3]``.
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from app.ui.foxglove_bridge import FoxgloveEndpoint
from bench.bench_live import chair, session_lateness
from tests.foxglove_client import FoxgloveClient

VARIANTS = (
    "peer: no Foxglove server",
    "Foxglove server, no client",
    "Foxglove server + a client on every topic",
)


def _row(sessions: Path, variant: int, seconds: float) -> dict[str, float]:
    foxglove = FoxgloveEndpoint("127.0.0.1", 0) if variant > 0 else None
    received = [0]
    stop = threading.Event()
    with chair(sessions / f"row-{time.monotonic_ns()}", foxglove=foxglove) as (client, ui):
        assert ui is not None
        reader = None
        if variant == 2:
            assert ui.foxglove is not None
            url = f"ws://127.0.0.1:{ui.foxglove.port}"

            def read() -> None:
                with FoxgloveClient(url) as viewer:
                    viewer.subscribe(sorted(viewer.channels))
                    while not stop.is_set():
                        received[0] += len(viewer.receive(0.2))

            reader = threading.Thread(target=read, daemon=True)
            reader.start()
        time.sleep(1.0)
        path = client.recording.start("bench-foxglove")
        start = received[0]
        time.sleep(seconds)
        got = received[0] - start
        client.recording.stop()
        stop.set()
        if reader is not None:
            reader.join(timeout=5)
    return {**session_lateness(path), "rate": got / seconds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=40.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    rows: dict[int, list[dict[str, float]]] = {v: [] for v in range(len(VARIANTS))}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):
            for variant in range(len(VARIANTS)):
                rows[variant].append(_row(Path(tmp), variant, args.seconds))
    print(f"\n## Loop lateness with a live Foxglove view ({args.rounds} rounds × {args.seconds:.0f} s, ms)\n")
    print("| setup | p50 | p99 (median of rounds) | p99 per round | max | skipped | client msgs/s |")
    print("|---|---|---|---|---|---|---|")
    for variant, name in enumerate(VARIANTS):
        r = rows[variant]
        p99 = [x["p99"] for x in r]
        print(
            f"| {name} | {np.median([x['p50'] for x in r]):.3f} | {np.median(p99):.3f} | "
            f"{' / '.join(f'{v:.3f}' for v in p99)} | {max(x['max'] for x in r):.2f} | "
            f"{sum(x['skipped'] for x in r):.0f} | {np.median([x['rate'] for x in r]):.0f} |"
        )
    peer = float(np.median([x["p99"] for x in rows[0]]))
    viewed = float(np.median([x["p99"] for x in rows[2]]))
    print(f"\np99 with a client minus the peer: {viewed - peer:+.3f} ms (target ≤ +0.2 ms)")


if __name__ == "__main__":
    main()
