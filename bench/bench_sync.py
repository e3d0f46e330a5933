"""The fleet's object store: ``followme sync`` against the client's own bulk upload, a sync with nothing
new, and listing a large fleet from its index.

Against a real S3 API server on this machine (moto's server in a process of its own, 127.0.0.1), so
the figures are the client's and followme's overhead, not a network's:

- **sync of N sessions of S seconds** (distinct simulated sessions) into an empty prefix, against
  the **peer**: boto3's transfer manager uploading the same files, as many at once as the sync
  (``upload_file`` from a thread pool of the same size), into another prefix, in the same run;
- **a second sync with nothing new** (the folder unchanged): what a chair pays to check in;
- **listing a 10,000-session fleet** from its index (``followme review --list s3://…`` reads it), with
  the index written from synthetic entries.

``python -m bench.bench_sync [--sessions 200] [--seconds 30] [--fleet 10000]``
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from app.fleet.index import dump_index, index_key, load_index
from app.fleet.objectstore import S3Location
from app.fleet.remote import library_entries
from app.fleet.sync import UPLOAD_WORKERS, FleetSync, shared_transfer
from app.simulate import SimulateConfig, run_simulation
from tests.s3_server import BUCKET, client, s3_server


def _sessions(folder: Path, count: int, seconds: float) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(count):
        path = folder / f"s{k:04d}.mcap"
        run_simulation(
            SimulateConfig(out=path, scenario="random", controller="expert", duration_s=seconds, seed=k)
        )
        paths.append(path)
    old = time.time() - 60  # closed a minute ago: not "being recorded"
    for path in paths:
        os.utime(path, (old, old))
    return paths


def _bulk(paths: list[Path], prefix: str) -> float:
    """The peer: boto3's transfer manager, as many uploads at once as the sync, nothing else."""
    transfer = shared_transfer(client(), UPLOAD_WORKERS)
    start = time.perf_counter()
    with ThreadPoolExecutor(UPLOAD_WORKERS) as pool:
        list(pool.map(lambda p: transfer.upload_file(str(p), BUCKET, f"{prefix}/{p.name}"), paths))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--fleet", type=int, default=10_000)
    args = parser.parse_args()
    logging.disable(logging.INFO)  # moto's request log
    with tempfile.TemporaryDirectory() as tmp, s3_server(own_process=True):
        folder = Path(tmp) / "sessions"
        print(f"recording {args.sessions} simulated sessions of {args.seconds:.0f} s ...", flush=True)
        paths = _sessions(folder, args.sessions, args.seconds)
        megabytes = sum(p.stat().st_size for p in paths) / 1e6
        peer = _bulk(paths, "peer")
        location = S3Location(BUCKET, "fleet")
        first = FleetSync(client(), location, folder).run()
        second = FleetSync(client(), location, folder).run()
        peer_again = _bulk(paths, "peer2")

        template = load_index(client(), location)[0][0]
        big = S3Location(BUCKET, "big")
        entries = [
            dataclasses.replace(
                template, key=f"big/sessions/chair{k % 20:02d}/s{k:05d}.mcap", chair_id=f"chair{k % 20:02d}"
            )
            for k in range(args.fleet)
        ]
        body = dump_index(entries)
        client().put_object(Bucket=BUCKET, Key=index_key(big), Body=body)
        start = time.perf_counter()
        listed = library_entries(big.url(), client())
        listing = time.perf_counter() - start
        assert len(listed) == args.fleet

    print(
        f"\n## Fleet sync ({args.sessions} sessions of {args.seconds:.0f} s, {megabytes:.1f} MB; "
        "moto on 127.0.0.1)\n"
    )
    print("| what | seconds | vs peer |\n|---|---|---|")
    peer_best = min(peer, peer_again)
    print(f"| peer: boto3's S3Transfer, {UPLOAD_WORKERS} at once (best of 2) | {peer_best:.2f} | 1.00 |")
    print(
        f"| followme sync, first (hash, summary, upload, index) | {first.seconds:.2f} | "
        f"{first.seconds / peer_best:.2f} |"
    )
    print(f"| followme sync, nothing new | {second.seconds:.3f} | – |")
    print(
        f"| listing a {args.fleet:,}-session fleet from its index ({len(body) / 1e6:.1f} MB) | "
        f"{listing:.3f} | – |"
    )
    print(
        f"\nsent {len(first.uploaded)}, then {len(second.uploaded)} sent and {second.unchanged} unchanged; "
        f"targets: ≤ 1.3× the peer, ≤ 1 s with nothing new, ≤ 2 s to list"
    )


if __name__ == "__main__":
    main()
