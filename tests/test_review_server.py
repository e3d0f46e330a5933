"""The review server without a browser: the gateway's checks, and the plot frame's socket protocol."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect as ws_connect
from websockets.sync.connection import Connection

from app.simulate import SimulateConfig, run_simulation
from app.ui.review.server import ReviewUI
from app.ui.server import UiConfig
from tests.live_helpers import wait_until

TOKEN = "review-token-123"


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("review-server") / "line.mcap"
    run_simulation(SimulateConfig(out=path, scenario="line", controller="expert", duration_s=10))
    return path


@pytest.fixture
def ui(session: Path) -> Iterator[ReviewUI]:
    review = ReviewUI([session.parent], UiConfig(port=0, token=TOKEN))
    review.start()
    try:
        yield review
    finally:
        review.close()


def _status(url: str) -> int:
    try:
        with urllib.request.urlopen(url, timeout=5) as response:
            return int(response.status)
    except urllib.error.HTTPError as exc:
        return exc.code


def connect(url: str, **kwargs: Any) -> Connection:
    return ws_connect(url, max_queue=None, **kwargs)


def _receive(ws: Connection, kind: str) -> dict[str, Any]:
    while True:
        message = json.loads(ws.recv(timeout=5))
        if message["type"] == kind:
            return dict(message)


def test_without_the_token_nothing_is_served_and_no_socket_opens(ui: ReviewUI) -> None:
    base = f"http://127.0.0.1:{ui.gateway.port}"
    assert _status(base + "/") == 403 and _status(base + "/review-plots.html") == 403
    assert _status(base + "/review-plots-frame") == 403
    assert _status(base + "/review-plots.js") == 200  # code only, for the frame on the other site
    assert _status(base + f"/review-plots.html?token={TOKEN}") == 200
    assert _status(base + f"/teleop.html?token={TOKEN}") != 200  # no teleop on a review server
    for path in ("/review/ws", "/review-plots.js", "/"):
        with pytest.raises(InvalidStatus):
            connect(f"ws://127.0.0.1:{ui.gateway.port}{path}", subprotocols=["viser-v1.1.1"])
    with pytest.raises(InvalidStatus):
        connect(f"ws://127.0.0.1:{ui.gateway.port}/review/ws?token={TOKEN}", origin="http://evil.example")


def test_the_plot_socket_sends_layout_windows_and_playhead_and_takes_seeks(
    ui: ReviewUI, session: Path
) -> None:
    url = f"ws://127.0.0.1:{ui.gateway.port}/review/ws?token={TOKEN}"
    with connect(url) as ws:
        assert _receive(ws, "session")["id"] is None  # nothing open yet
        assert ui.open(str(session)) is None
        layout = _receive(ws, "session")
        assert layout["id"] == str(session) and layout["duration_s"] == pytest.approx(9.98)
        assert [p["key"] for p in layout["panels"]] == ["range", "aoa", "v", "omega", "distance", "offset"]
        assert layout["bands"]["modes"] == [{"t0": 0.0, "t1": pytest.approx(10.0), "mode": "manual"}]
        ws.send(json.dumps({"type": "view", "t0": 2.0, "t1": 4.0, "buckets": 20}))
        window = _receive(ws, "window")
        assert window["t0"] == 2.0 and 10 <= len(window["t"]) <= 20  # about one bucket a pixel asked for
        assert set(window["series"]) >= {"r1", "offset"}
        ws.send(json.dumps({"type": "seek", "t": 5.0}))
        assert wait_until(lambda: ui.player.row == 250, 3.0)
        # a playhead sent before the seek (on opening) may still be on its way: read up to this one
        while (playhead := _receive(ws, "playhead"))["t"] != pytest.approx(5.0):
            assert playhead["t"] == pytest.approx(0.0), playhead
        for bad, problem in (
            ("not json", "JSON object"),
            (json.dumps({"type": "view", "t0": 3}), "view needs"),
            (json.dumps({"type": "view", "t0": 3, "t1": 1, "buckets": 5}), "t0 <= t1"),
            (json.dumps({"type": "seek"}), "seek needs"),
            (json.dumps({"type": "fly"}), "unknown message type"),
        ):
            ws.send(bad)
            assert problem in _receive(ws, "error")["message"]
    with connect(url) as late:  # a frame that connects later starts at the playhead
        assert _receive(late, "session")["id"] == str(session)
        assert _receive(late, "playhead")["t"] == pytest.approx(5.0)
