"""``followme review`` and ``followme compare`` as a user runs them: real processes, real files."""

from __future__ import annotations

import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

from tests.conftest import write_crashed
from tests.test_cli import followme, one_json_object


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("review-cli")
    for controller in ("expert", "baseline"):
        done = followme(
            "simulate", "--scenario", "line", "--controller", controller, "--duration", "8",
            "--out", str(root / f"{controller}.mcap"),
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
    write_crashed(root / "expert.mcap", root / "crashed.mcap")
    return root


def test_review_list_prints_the_library_with_the_truncated_file_flagged(folder: Path) -> None:
    done = followme("review", str(folder), "--list", "--json")
    assert done.returncode == 0, done.stderr
    entries = one_json_object(done.stdout)["entries"]
    assert [(Path(e["path"]).name, e["status"]) for e in entries] == [
        ("expert.mcap", "ok"),
        ("baseline.mcap", "ok"),
        ("crashed.mcap", "truncated"),
    ]
    assert entries[1]["modes"] == {"baseline": 1.0}
    text = followme("review", str(folder), "--list")
    assert "TRUNCATED" in text.stdout and "followme recover" in text.stdout


def test_review_of_a_missing_folder_exits_2(tmp_path: Path) -> None:
    done = followme("review", str(tmp_path / "nowhere"), "--list", "--json")
    assert done.returncode == 2 and "no such file or folder" in one_json_object(done.stdout)["error"]
    bad = followme("review", str(tmp_path), "--open", str(tmp_path / "x.mcap"), "--port", "0", "--json")
    assert bad.returncode == 2 and "x.mcap" in one_json_object(bad.stdout)["error"]


def test_review_serves_the_page_and_stops_on_sigterm(folder: Path) -> None:
    child = subprocess.Popen(
        [sys.executable, "-m", "followme", "review", str(folder), "--port", "0", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        url = one_json_object(child.stdout.readline())["url"]
        page = urllib.request.urlopen(url, timeout=10).read()
        assert b"<html" in page.lower()
        plots = urllib.request.urlopen(url.rstrip("/") + "/review-plots.html", timeout=10).read()
        assert b"review-plots.js" in plots
    finally:
        child.send_signal(signal.SIGTERM)
        out, _ = child.communicate(timeout=20)
    assert child.returncode == 0 and out == ""  # one JSON line, already read: nothing more on stdout


def test_compare_puts_two_sessions_side_by_side(folder: Path) -> None:
    done = followme("compare", str(folder / "expert.mcap"), str(folder / "baseline.mcap"), "--json")
    assert done.returncode == 0, done.stderr
    payload = one_json_object(done.stdout)
    rows = {r["key"]: r for r in payload["rows"]}
    assert rows["angle_mae_deg"]["a"] == pytest.approx(payload["a"]["angle_mae_deg"])
    assert rows["angle_mae_deg"]["better"] in ("a", "b")
    text = followme("compare", str(folder / "expert.mcap"), str(folder / "baseline.mcap"))
    assert "| angle MAE (°) |" in text.stdout
    bad = followme("compare", str(folder / "crashed.mcap"), str(folder / "nope.mcap"), "--json")
    assert bad.returncode == 2
