"""A real live chair for tests: the simulator, the real-time loop, the viser UI and its gateway."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from app.core.runtime import LiveConfig, LiveRuntime
from app.ui.server import LiveUI, UiConfig


@contextmanager
def live_chair(
    sessions: Path,
    *,
    host: str = "127.0.0.1",
    token: str | None = None,
    operator: str = "browser",
    scenario: str = "line",
) -> Iterator[LiveUI]:
    """Start a simulated chair with its UI on a free port of ``host``; stop everything after."""
    config = LiveConfig(
        sessions=sessions, policies=sessions / "policies", scenario=scenario, operator=operator
    )
    runtime = LiveRuntime(config)
    ui = LiveUI(runtime, UiConfig(host=host, port=0, token=token))
    ui.start()
    runtime.start()
    try:
        yield ui
    finally:
        runtime.recording.stop()
        ui.close()
        runtime.close()


def wait_until(predicate: Callable[[], bool], timeout_s: float = 5.0, period_s: float = 0.005) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return predicate()


def ws_url(ui: LiveUI, path: str = "/teleop/ws") -> str:
    return f"ws://127.0.0.1:{ui.gateway.port}{path}"
