"""Live UI benchmarks: teleop latency, loop lateness with a browser connected, memory over a session.

Run: ``python bench/bench_live.py [--presses 200] [--lateness-seconds 60] [--memory-minutes 30]``

Everything is real: the simulator on the real-time 50 Hz loop, the viser UI behind the gateway, Debian's
Chromium (headless, software WebGL) driven by Playwright on the same 2-core machine.

1. **Key press → command applied in the loop**, over ``--presses`` presses on localhost: from the
   moment Playwright presses W in the page to the first loop tick that applies a forward speed
   (a sink on the loop thread timestamps it). Measured on the standalone teleop page (what a phone
   shows) and on the teleop panel inside the viser UI. Peer in the same run: a Python WebSocket
   client sending the same command message, i.e. the floor set by the loop's 20 ms tick grid.
   Target: p95 ≤ 30 ms.
2. **Loop lateness at 50 Hz** with one browser showing the viser UI (scene at 25 Hz, status, plots),
   the teleop panel driving and the session recording; then the same with an LSTM-RA policy predicting
   in shadow mode, whose step time is reported too (issue 3's target: p99 ≤ 0.5 ms while the loop,
   recorder and UI run); then the same while LSTM retrains run back to back in their child process
   (issue 6). The last two rows repeat shadow and retrain with the browser held to the second core
   (``sched_setaffinity``), standing in for the tablet or phone that shows the UI in the field: a
   software-rendering Chromium on the chair's own two cores is this machine's artefact, not the
   field's. Peer: the same loop, recording, with no UI and no browser. Target p99 ≤ 2 ms.
3. **Memory** (``--memory-minutes``, 0 to skip): this process's resident size sampled every 30 s
   over a real-time session with the browser connected, driving on and off and recording. Target: no
   growth beyond 50 MB after the first minute.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.core.runtime import LiveConfig, LiveRuntime
from app.evaluation.shadow import ShadowTracker, TimedController
from app.ui.server import LiveUI, UiConfig
from recorder.model import TICK_PERIOD_S, Mode, Tick
from tests.browser import chromium


def lstm_checkpoint(folder: Path) -> Path:
    """A small LSTM-RA policy trained on 60 s of simulated demonstrations (2 epochs: timing only)."""
    from app.simulate import SimulateConfig, run_simulation
    from trainer.checkpoint import save_checkpoint
    from trainer.config import TrainConfig
    from trainer.train import train

    demo = folder / "demo.mcap"
    run_simulation(SimulateConfig(out=demo, scenario="random", controller="expert", duration_s=60, seed=0))
    result = train([demo], TrainConfig(model="lstm", inputs="RA", epochs=2))
    return save_checkpoint(result, folder / "lstm")


class ForwardWatch:
    """Tick sink: wall time (perf_counter) of the first tick applying v > 0 after ``arm()``."""

    def __init__(self) -> None:
        self._armed = False
        self.hit_at: float | None = None
        self.event = threading.Event()

    def arm(self) -> None:
        self.hit_at = None
        self.event.clear()
        self._armed = True

    def on_tick(self, tick: Tick) -> None:
        if self._armed and tick.applied.v > 0.0:
            self.hit_at = time.perf_counter()
            self._armed = False
            self.event.set()


def _stopped(ui: LiveUI) -> bool:
    tick = ui.runtime.loop.last_tick
    return tick is not None and tick.applied.v == 0.0


def _wait(predicate: Any, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.002)
    return False


def press_latencies(ui: LiveUI, watch: ForwardWatch, press: Any, release: Any, n: int) -> list[float]:
    """``n`` press → applied latencies (ms); ``press`` / ``release`` act in the client."""
    rng = random.Random(0)
    out: list[float] = []
    for _ in range(n):
        _wait(lambda: _stopped(ui), 2.0)
        time.sleep(rng.uniform(0.03, 0.07))  # a random phase against the 20 ms tick grid
        watch.arm()
        start = time.perf_counter()
        press()
        if watch.event.wait(2.0) and watch.hit_at is not None:
            out.append((watch.hit_at - start) * 1e3)
        release()
    return out


def socket_presser(ui: LiveUI) -> tuple[Any, Any, Any]:
    from websockets.sync.client import connect

    ws = connect(f"ws://127.0.0.1:{ui.gateway.port}/teleop/ws?name=peer", max_queue=None)
    seq = [0]

    def send(deadman: bool) -> None:
        seq[0] += 1
        ws.send(json.dumps({"type": "cmd", "seq": seq[0], "v": 0.8, "omega": 0, "deadman": deadman}))

    return (lambda: send(True)), (lambda: send(False)), ws


def _stats(values: list[float]) -> str:
    if not values:
        return "no samples"
    a = np.asarray(values)
    return f"{np.percentile(a, 50):6.1f} | {np.percentile(a, 95):6.1f} | {a.max():6.1f} | {len(a)}"


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def bench_latency(browser: Any, sessions: Path, presses: int) -> None:
    print(f"\n## Key press → command applied in the loop ({presses} presses, ms)\n")
    print("| client | p50 | p95 | max | n |\n|---|---|---|---|---|")
    runtime = LiveRuntime(LiveConfig(sessions=sessions, scenario="line"))
    ui = LiveUI(runtime, UiConfig(port=0, scene_hz=float(__import__("os").environ.get("SCENE_HZ", 25))))
    watch = ForwardWatch()
    runtime.loop.add_sink_now(watch)
    ui.start()
    runtime.start()
    try:
        press, release, ws = socket_presser(ui)
        peer = press_latencies(ui, watch, press, release, presses)
        ws.close()
        page = browser.new_page()
        page.goto(ui.gateway.url("/teleop.html") + "?name=bench")
        page.locator("#status").filter(has_text="connected").wait_for(timeout=15_000)
        page.locator("#readout").click()
        alone = press_latencies(
            ui, watch, lambda: page.keyboard.down("w"), lambda: page.keyboard.up("w"), presses
        )
        page.close()
        _wait(lambda: not ui.runtime.hub.clients, 2.0)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(ui.url)
        frame = page.frame_locator("iframe[title=teleop]")
        frame.locator("#status").filter(has_text="connected").wait_for(timeout=30_000)
        frame.locator("#readout").click()
        embedded = press_latencies(
            ui, watch, lambda: page.keyboard.down("w"), lambda: page.keyboard.up("w"), presses
        )
        page.close()
    finally:
        ui.close()
        runtime.close()
    print(f"| peer: Python WebSocket client | {_stats(peer)} |")
    print(f"| teleop page, standalone (phone) | {_stats(alone)} |")
    print(f"| teleop panel inside the viser UI | {_stats(embedded)} |")


def hold_browser_to(cpus: set[int]) -> int:
    """Restrict every Chromium process and thread to ``cpus`` (later renderers inherit it); returns
    how many threads were moved."""
    moved = 0
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes()
            threads = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        if b"chrom" not in command:
            continue
        for thread in threads:
            try:
                os.sched_setaffinity(int(thread), cpus)
                moved += 1
            except OSError:
                pass
    return moved


def _lateness(
    seconds: float,
    sessions: Path,
    browser: Any | None,
    policy: Path | None = None,
    retrain_on: Path | None = None,
) -> dict[str, float]:
    runtime = LiveRuntime(LiveConfig(sessions=sessions, policies=sessions / "policies", scenario="random"))
    ui = LiveUI(runtime, UiConfig(port=0)) if browser is not None else None
    if ui is not None:
        ui.start()
    runtime.start()
    page = None
    timer: ShadowTracker | None = None
    try:
        if policy is not None:
            from trainer.policy import PolicyController

            # its step window holds exactly the measured stretch: the steps before it drop out
            timer = ShadowTracker(step_window=round(seconds / TICK_PERIOD_S))
            runtime.loop.set_policy(TimedController(PolicyController.load(policy), timer))
            _wait(lambda: runtime.has_policy, 2.0)
            runtime.request_mode(Mode.SHADOW)
        runtime.recording.start("bench-lateness")
        if ui is not None and browser is not None:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(ui.url)
            frame = page.frame_locator("iframe[title=teleop]")
            frame.locator("#status").filter(has_text="connected").wait_for(timeout=30_000)
            frame.locator("#readout").click()
            page.keyboard.down("w")
        retrains = 0

        def retrain() -> Any:
            # LSTM retrains back to back in their child process, the whole window long
            from app.retrain import RetrainRequest

            nonlocal retrains
            retrains += 1
            request = RetrainRequest(sessions=(str(retrain_on),), model="lstm", epochs=500)
            return runtime.start_retrain(request)

        job = retrain() if retrain_on is not None else None
        if job is not None:
            _wait(lambda: job.poll().epoch >= 1, 120.0)
        runtime.loop.stats.lateness_s.clear()
        skipped0 = runtime.loop.stats.skipped
        cpu0, wall0 = time.process_time(), time.perf_counter()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            time.sleep(0.05)
            status = runtime.poll_retrain() if job is not None else None
            if status is not None and status.state != "running":  # done (now the shadow candidate)
                job = retrain()
        if job is not None and job.poll().state == "running":
            job.cancel()
        cpu = (time.process_time() - cpu0) / (time.perf_counter() - wall0)
        late = np.asarray(runtime.loop.stats.lateness_s) * 1e3
        if page is not None:
            page.keyboard.up("w")
            page.close()
        runtime.recording.stop()
    finally:
        if ui is not None:
            ui.close()
        runtime.close()
    steps = timer.metrics() if timer is not None else None
    return {
        "step_p50_us": steps.step_p50_us if steps is not None else float("nan"),
        "step_p99_us": steps.step_p99_us if steps is not None else float("nan"),
        "p50": float(np.percentile(late, 50)),
        "p99": float(np.percentile(late, 99)),
        "max": float(late.max()),
        "ticks": float(len(late)),
        "cpu": cpu * 100,
        "skipped": float(runtime.loop.stats.skipped - skipped0),
        "retrains": float(retrains),
    }


def bench_lateness(browser: Any, sessions: Path, seconds: float) -> None:
    print(f"\n## Loop lateness at 50 Hz, recording, {seconds:.0f} s each (ms)\n")
    print("| setup | p50 | p99 | max | ticks | skipped | server CPU % of a core |")
    print("|---|---|---|---|---|---|---|")
    policy = lstm_checkpoint(sessions)
    demo = sessions / "demo.mcap"
    rows = [
        ("peer: loop + recorder, no UI, no browser", _lateness(seconds, sessions, None)),
        ("viser UI + browser driving + recording", _lateness(seconds, sessions, browser)),
        ("… + LSTM-RA policy in shadow mode", _lateness(seconds, sessions, browser, policy)),
        (
            "… + LSTM retrains back to back (child process, 1 thread, SCHED_IDLE)",
            _lateness(seconds, sessions, browser, policy, retrain_on=demo),
        ),
    ]
    every = os.sched_getaffinity(0)
    if len(every) > 1:
        held = {max(every)}
        hold_browser_to(held)
        rows += [
            (f"browser held to CPU {max(every)}: UI + shadow", _lateness(seconds, sessions, browser, policy)),
            (
                f"browser held to CPU {max(every)}: … + retrains back to back",
                _lateness(seconds, sessions, browser, policy, retrain_on=demo),
            ),
        ]
        hold_browser_to(every)
    for name, r in rows:
        print(
            f"| {name} | {r['p50']:.3f} | {r['p99']:.3f} | {r['max']:.2f} | {r['ticks']:.0f} | "
            f"{r['skipped']:.0f} | {r['cpu']:.1f} |"
        )
    print(f"\n{rows[3][1]['retrains']:.0f} retrains started during the first retrain row's window.")
    r = rows[2][1]
    print(
        f"\nLSTM-RA policy step on the loop thread, UI + browser + recording: "
        f"p50 {r['step_p50_us']:.0f} µs, p99 {r['step_p99_us']:.0f} µs (target p99 ≤ 500 µs)"
    )


def bench_memory(browser: Any, sessions: Path, minutes: float) -> None:
    print(f"\n## Memory over a {minutes:.0f}-minute real-time session (MB, this process)\n")
    runtime = LiveRuntime(LiveConfig(sessions=sessions, scenario="random", duration_s=minutes * 60 + 600))
    ui = LiveUI(runtime, UiConfig(port=0))
    ui.start()
    runtime.start()
    samples: list[tuple[float, float]] = []
    try:
        runtime.recording.start("bench-memory")
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(ui.url)
        frame = page.frame_locator("iframe[title=teleop]")
        frame.locator("#status").filter(has_text="connected").wait_for(timeout=30_000)
        frame.locator("#readout").click()
        start = time.monotonic()
        next_sample = start
        driving = False
        while time.monotonic() - start < minutes * 60:
            now = time.monotonic()
            if now >= next_sample:
                samples.append(((now - start) / 60, rss_mb()))
                print(f"  {samples[-1][0]:5.1f} min  {samples[-1][1]:7.1f} MB", file=sys.stderr, flush=True)
                next_sample += 30.0
            if driving:
                page.keyboard.up("w")
            else:
                page.keyboard.down("w")
            driving = not driving
            page.wait_for_timeout(3000)  # keeps Playwright's event loop serviced
        page.keyboard.up("w")
        page.close()
        session = runtime.recording.stop()
    finally:
        ui.close()
        runtime.close()
    first = next((mb for t, mb in samples if t >= 1.0), samples[0][1])
    print("| minute | RSS MB |\n|---|---|")
    for t, mb in samples[:: max(1, len(samples) // 12)]:
        print(f"| {t:.1f} | {mb:.1f} |")
    print(
        f"\ngrowth after minute 1: {samples[-1][1] - first:+.1f} MB (target ≤ 50); "
        f"peak {max(mb for _, mb in samples):.1f} MB; session {session.ticks if session else 0} ticks"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presses", type=int, default=200)
    parser.add_argument("--lateness-seconds", type=float, default=60.0)
    parser.add_argument("--memory-minutes", type=float, default=30.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, chromium() as browser:
        sessions = Path(tmp)
        if args.presses > 0:
            bench_latency(browser, sessions, args.presses)
        if args.lateness_seconds > 0:
            bench_lateness(browser, sessions, args.lateness_seconds)
        if args.memory_minutes > 0:
            bench_memory(browser, sessions, args.memory_minutes)


if __name__ == "__main__":
    main()
