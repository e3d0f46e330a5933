"""Radio parser throughput: how much of one CPU core decoding each format costs at its device's rate.

Run: ``PYTHONPATH=. python bench/bench_devices.py [--frames 50000] [--json]``

For each format, ``--frames`` measurements are encoded as the device sends them (``app.devices``'
encoders), then fed to the format's streaming parser in 256-byte pieces (what a serial read returns
at these rates). Peer, in the same run: the same bytes split by the fastest thing that could stand in
for a parser: ``struct.iter_unpack`` over the binary frames, ``bytes.split`` + ``float`` for the
text formats (no resynchronisation, no checks). Reported: frames per second, MB/s, and the share of a
core that parsing takes for two radios at 50 Hz each.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import struct
import time
from typing import Any

from app.devices.formats import FORMATS

RATE_HZ = 50.0
RADIOS = 2


def _frames(name: str, count: int) -> bytes:
    rng = random.Random(1)
    encode = FORMATS[name].encode
    frames = (encode(k, rng.uniform(0.5, 20.0), math.radians(rng.uniform(-60, 60))) for k in range(count))
    return b"".join(frames)


def _parse(name: str, data: bytes) -> tuple[float, int]:
    parser = FORMATS[name].parser()
    started = time.perf_counter()
    found = 0
    for at in range(0, len(data), 256):
        found += len(parser.feed(data[at : at + 256], 0))
    return time.perf_counter() - started, found


def _peer(name: str, data: bytes, count: int) -> float:
    started = time.perf_counter()
    if name == "nlink":
        size = len(data) // count
        layout = struct.Struct("<BBHBBIIxxxxHBBB3shBBxxB")
        assert layout.size == size
        for fields in layout.iter_unpack(data):
            _ = fields[12]
    else:
        for line in data.split(b"\n"):
            for part in line.split(b","):
                if part[:1].isdigit():
                    float(part.split(b"=")[-1].rstrip(b"]}\r") or 0)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=50_000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows: dict[str, Any] = {}
    for name in FORMATS:
        data = _frames(name, args.frames)
        seconds, found = _parse(name, data)
        if found != args.frames:
            raise RuntimeError(f"{name}: decoded {found} of {args.frames}")
        peer = _peer(name, data, args.frames)
        rows[name] = {
            "bytes_per_frame": len(data) / args.frames,
            "frames_per_s": args.frames / seconds,
            "mb_per_s": len(data) / seconds / 1e6,
            "core_share_at_2x50hz": RADIOS * RATE_HZ * seconds / args.frames,
            "peer_frames_per_s": args.frames / peer,
        }
    if args.json:
        print(json.dumps({"frames": args.frames, "rows": rows}))
        return
    print(f"\n## Radio parsers ({args.frames:,} frames each, fed in 256-byte reads)\n")
    print("| format | bytes/frame | frames/s | MB/s | core, 2 radios × 50 Hz | peer frames/s (no checks) |")
    print("|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(
            f"| {name} | {r['bytes_per_frame']:.0f} | {r['frames_per_s']:,.0f} | {r['mb_per_s']:.2f} "
            f"| {100 * r['core_share_at_2x50hz']:.3f} % | {r['peer_frames_per_s']:,.0f} |"
        )


if __name__ == "__main__":
    main()
