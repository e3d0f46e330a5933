"""Session library listing speed: a folder of 200 sessions (issue 7's target: listed in ≤ 2 s).

Run: ``python bench/bench_review.py [--sessions 200] [--seconds 30] [--json]``

Writes ``--sessions`` real sessions (the simulator's demonstrator on ``random``, ``--seconds`` each,
one seed per session, through the real recorder) into a temporary folder, then times, cold and warm
(the file cache is not dropped, so "cold" is only the first pass of this process):

1. ``app.review.library.scan_library`` on the folder: every session's name, date, duration, mode
   shares, interventions, events, policy and notes from its summary and metadata records;
2. peer, in the same run: rosbags' reader (``rosbags.rosbag2.Reader``, which opens a bare ``.mcap``)
   opening each file for its duration, message count and topics, the metadata a generic bag tool gets.

Prints a table (and one JSON object with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from app.review.library import scan_library
from app.simulate import SimulateConfig, run_simulation


def write_sessions(folder: Path, count: int, seconds: float) -> float:
    """``count`` recorded sessions in ``folder``; returns their total size in MB."""
    for seed in range(count):
        run_simulation(
            SimulateConfig(
                out=folder / f"session-{seed:03d}.mcap",
                scenario="random",
                controller="expert",
                duration_s=seconds,
                seed=seed,
            )
        )
    return sum(p.stat().st_size for p in folder.glob("*.mcap")) / 1e6


def time_library(folder: Path) -> tuple[float, int]:
    started = time.perf_counter()
    entries = scan_library([folder])
    elapsed = time.perf_counter() - started
    if not all(e.ok for e in entries):
        raise RuntimeError("a benchmark session could not be listed")
    return elapsed, len(entries)


def time_rosbags(folder: Path) -> tuple[float, int]:
    from rosbags.rosbag2 import Reader

    started = time.perf_counter()
    listed = 0
    for path in sorted(folder.glob("*.mcap")):
        with Reader(path) as reader:
            _ = (reader.duration, reader.message_count, [c.topic for c in reader.connections])
        listed += 1
    return time.perf_counter() - started, listed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print(f"writing {args.sessions} sessions of {args.seconds:.0f} s…", file=sys.stderr)
        megabytes = write_sessions(folder, args.sessions, args.seconds)
        rows: dict[str, Any] = {}
        for label in ("cold", "warm"):
            rows[f"library ({label})"] = time_library(folder)
            rows[f"peer: rosbags Reader ({label})"] = time_rosbags(folder)
    result = {
        "sessions": args.sessions,
        "seconds_each": args.seconds,
        "total_mb": megabytes,
        "rows": {name: {"seconds": s, "files": n} for name, (s, n) in rows.items()},
        "target_s": 2.0,
    }
    if args.json:
        print(json.dumps(result))
        return
    print(f"\n## Listing {args.sessions} sessions ({args.seconds:.0f} s each, {megabytes:.0f} MB in all)\n")
    print("| reader | files | seconds | ms per file |\n|---|---|---|---|")
    for name, (seconds, files) in rows.items():
        print(f"| {name} | {files} | {seconds:.3f} | {1e3 * seconds / files:.2f} |")
    print("\ntarget: the library lists 200 sessions in ≤ 2 s")


if __name__ == "__main__":
    main()
