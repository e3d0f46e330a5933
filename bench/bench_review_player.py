"""Opening and scrubbing a 30-minute session in the review player (issue 7's targets).

Run: ``PYTHONPATH=. python bench/bench_review_player.py [--minutes 30] [--scrub-s 5] [--no-browser] [--json]``

Records one ``--minutes`` session (90,000 ticks for 30 min) with the simulator through the real
recorder, then measures, in one run:

**Opening** (target ≤ 2 s), each cold (first pass of this process) and warm:

1. ``app.review.session.open_review``: everything the player needs (arrays, poses, leader estimates,
   plot channels, bands, events) and the first plot window (600 buckets);
2. ``recorder.reader.read_session`` alone (the arrays);
3. peer: rosbags' ``Reader`` streaming every message of the same file with ``deserialize_cdr``
   (what a player built on rosbags reads before it can show the session).

**Scrubbing** (target ≥ 20 scene updates per second) with a real browser (Debian's Chromium) on the
review page: the pointer is dragged across a plot for ``--scrub-s`` seconds, then the slider is
dragged likewise. Counted: the frames the player rendered per second (each one updates the scene, the
readout and the plots' playhead) and each frame's server time; in the browser, the playhead changes
the plot frame received per second. Peer for seeking: a player on rosbags' reader, which fetches
each seek's tick with ``Reader.messages(start=, stop=)`` (one decode per seek, no scene).

Prints a table (and one JSON object with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.review.session import open_review
from app.simulate import SimulateConfig, run_simulation
from recorder.reader import read_session
from recorder.schemas import typestore


def record(path: Path, minutes: float) -> int:
    run_simulation(
        SimulateConfig(out=path, scenario="random", controller="expert", duration_s=minutes * 60, seed=7)
    )
    return len(read_session(path))


def time_open(path: Path) -> float:
    started = time.perf_counter()
    review = open_review(path)
    review.window(0.0, review.duration_s, 600)
    return time.perf_counter() - started


def time_read(path: Path) -> float:
    started = time.perf_counter()
    read_session(path)
    return time.perf_counter() - started


def time_rosbags(path: Path) -> tuple[float, int]:
    from rosbags.rosbag2 import Reader

    store, messages = typestore(), 0
    started = time.perf_counter()
    with Reader(path) as reader:
        for connection, _, raw in reader.messages():
            store.deserialize_cdr(raw, connection.msgtype)
            messages += 1
    return time.perf_counter() - started, messages


def rosbags_seeks(path: Path, seconds: float) -> dict[str, float]:
    """Random seeks answered by rosbags' reader: the messages of one tick, decoded."""
    from rosbags.rosbag2 import Reader

    arrays = read_session(path)
    stamps = arrays.stamp_ns
    rng = random.Random(3)
    store = typestore()
    times = []
    with Reader(path) as reader:
        deadline = time.perf_counter() + seconds
        while time.perf_counter() < deadline:
            stamp = int(stamps[rng.randrange(len(stamps))])
            started = time.perf_counter()
            for connection, _, raw in reader.messages(start=stamp, stop=stamp + 1):
                store.deserialize_cdr(raw, connection.msgtype)
            times.append(time.perf_counter() - started)
    per = np.asarray(times) * 1e3
    return {
        "seeks_per_s": len(times) / float(per.sum() / 1e3),
        "p50_ms": float(np.median(per)),
        "p99_ms": float(np.percentile(per, 99)),
    }


DRAG_JS = """async ([selector, seconds, kind]) => {
  // A drag as a touch screen or mouse delivers it: events at 60 Hz in the page that owns the control.
  const target = document.querySelector(selector);
  const r = target.getBoundingClientRect();
  const y = r.top + r.height / 2;
  const steps = Math.round(seconds * 60);
  const at = (x) => ({clientX: x, clientY: y, pointerId: 1, bubbles: true, isPrimary: true,
                      pointerType: "mouse", buttons: 1, button: 0});
  const fire = (type, x, on) => on.dispatchEvent(kind === "pointer"
      ? new PointerEvent(type, at(x)) : new MouseEvent(type.replace("pointer", "mouse"), at(x)));
  fire("pointerdown", r.left + 5, target);
  const start = performance.now();
  for (let k = 1; k <= steps; k++) {
    const wait = start + k * 1000 / 60 - performance.now();
    if (wait > 0) await new Promise((done) => setTimeout(done, wait));
    fire("pointermove", r.left + 5 + (r.width - 10) * k / steps, kind === "pointer" ? target : document);
  }
  fire("pointerup", r.right - 5, kind === "pointer" ? target : document);
  return (performance.now() - start) / 1000;
}"""
FRAME_COUNTER_JS = """() => { window.__rafs = 0;
  const loop = () => { window.__rafs++; requestAnimationFrame(loop); }; requestAnimationFrame(loop); }"""


def scrub_in_browser(path: Path, seconds: float) -> dict[str, dict[str, float]]:
    """Drag a plot (in its frame) and the time slider (in the main page) with the 3D scene open."""
    from app.ui.review.server import ReviewUI
    from app.ui.server import UiConfig
    from tests.browser import chromium

    ui = ReviewUI([path.parent], UiConfig(port=0))
    render = ui._render
    frame_ms: list[float] = []

    def timed(row: int) -> None:
        started = time.perf_counter()
        render(row)
        frame_ms.append((time.perf_counter() - started) * 1e3)

    ui.player._render = timed
    ui.start()
    results: dict[str, dict[str, float]] = {}
    try:
        problem = ui.open(str(path))
        if problem:
            raise RuntimeError(problem)
        with chromium() as browser:
            page = browser.new_page(viewport={"width": 1500, "height": 1000})
            page.goto(ui.url)
            page.frame_locator("iframe[title=plots]").locator(f"body[data-session$='{path.name}']").wait_for(
                timeout=30_000
            )
            plots = next(f for f in page.frames if "review-plots.html" in f.url)
            page.evaluate(FRAME_COUNTER_JS)
            page.wait_for_timeout(1500)
            drags = (
                ("plot drag (its frame)", plots, "[data-testid=plot-range]", "pointer"),
                ("slider drag (main page)", page.main_frame, ".mantine-Slider-trackContainer", "mouse"),
            )
            for name, frame, selector, kind in drags:
                frame_ms.clear()
                frames_before, rafs_before = ui.player.frames, page.evaluate("() => window.__rafs")
                elapsed = float(frame.evaluate(DRAG_JS, [selector, seconds, kind]))
                frames = ui.player.frames - frames_before
                rafs = page.evaluate("() => window.__rafs") - rafs_before
                page.wait_for_timeout(500)
                per = np.asarray(frame_ms) if frame_ms else np.zeros(1)
                results[name] = {
                    "seconds": elapsed,
                    "frames_per_s": frames / elapsed,
                    "frame_p50_ms": float(np.median(per)),
                    "frame_p99_ms": float(np.percentile(per, 99)),
                    "browser_frames_per_s": rafs / elapsed,
                }
            page.close()
    finally:
        ui.close()
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--scrub-s", type=float, default=5.0)
    parser.add_argument("--no-browser", action="store_true", help="skip the browser scrub")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.mcap"
        print(f"recording a {args.minutes:g}-minute session…", file=sys.stderr)
        ticks = record(path, args.minutes)
        size_mb = path.stat().st_size / 1e6
        opening: dict[str, float] = {}
        messages = 0
        for label in ("cold", "warm"):
            opening[f"open_review + first window ({label})"] = time_open(path)
            opening[f"read_session alone ({label})"] = time_read(path)
            seconds, messages = time_rosbags(path)
            opening[f"peer: rosbags Reader + deserialize_cdr ({label})"] = seconds
        peer_seeks = rosbags_seeks(path, 3.0)
        scrub = {} if args.no_browser else scrub_in_browser(path, args.scrub_s)
    result: dict[str, Any] = {
        "ticks": ticks,
        "messages": messages,
        "file_mb": size_mb,
        "open_s": opening,
        "scrub": scrub,
        "peer_rosbags_seeks": peer_seeks,
        "targets": {"open_s": 2.0, "scrub_fps": 20.0},
    }
    if args.json:
        print(json.dumps(result))
        return
    what = f"{ticks:,} ticks, {messages:,} messages, {size_mb:.0f} MB"
    print(f"\n## Opening a {args.minutes:g}-minute session ({what})\n")
    print("| reader | seconds |\n|---|---|")
    for name, seconds in opening.items():
        print(f"| {name} | {seconds:.3f} |")
    print(f"\n## Scrubbing (a real browser drags for {args.scrub_s:g} s, the 3D scene open)\n")
    print("| input | scene updates/s | update p50 ms | update p99 ms | page frames/s (software GL) |")
    print("|---|---|---|---|---|")
    for name, row in scrub.items():
        print(
            f"| {name} | {row['frames_per_s']:.1f} | {row['frame_p50_ms']:.2f} | {row['frame_p99_ms']:.2f} "
            f"| {row['browser_frames_per_s']:.1f} |"
        )
    print(
        f"| peer: rosbags Reader seek (decode one tick, no scene) | {peer_seeks['seeks_per_s']:.1f} seeks/s "
        f"| {peer_seeks['p50_ms']:.2f} | {peer_seeks['p99_ms']:.2f} | |"
    )
    print("\ntargets: open ≤ 2 s; scrubbing updates the scene at ≥ 20 frames per second")


if __name__ == "__main__":
    main()
