"""The session writer in a process of its own: the same file as the thread writer, and real crashes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from recorder.errors import WriterError
from recorder.reader import read_session, read_summary
from recorder.recover import recover
from recorder.synthetic import synthetic_ticks
from recorder.writer import SessionWriter
from recorder.writer_process import SessionWriterProcess
from tests.live_helpers import wait_until

ROOT = Path(__file__).resolve().parents[1]


def test_it_writes_what_the_thread_writer_writes(tmp_path: Path) -> None:
    ticks = list(synthetic_ticks(1500, seed=3))
    with SessionWriter(tmp_path / "thread.mcap", {"session_name": "same"}) as writer:
        writer.set_notes("notes")
        for tick in ticks:
            writer.write(tick)
        writer.add_attachment("policy/checkpoint.json", b'{"a": 1}', "application/json")
    process = SessionWriterProcess(tmp_path / "process.mcap", {"session_name": "same"})
    process.set_notes("notes")
    for tick in ticks:
        process.write(tick)
    process.add_attachment("policy/checkpoint.json", b'{"a": 1}', "application/json")
    stats = process.close()
    assert process.close() is stats  # idempotent
    a, b = read_session(tmp_path / "thread.mcap"), read_session(tmp_path / "process.mcap")
    assert stats.ticks == len(b) == len(a) == 1500
    for name in ("stamp_ns", "ranges", "aoas", "human", "applied", "flags", "mode", "lateness", "chair_pose"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.events == b.events and b.metadata["operator_notes"] == "notes"
    sa, sb = read_summary(tmp_path / "thread.mcap"), read_summary(tmp_path / "process.mcap")
    assert sa.tick_count == sb.tick_count
    stats_a, stats_b = (dict(s.metadata_records)["followme.stats"] for s in (sa, sb))
    assert stats_a == stats_b  # ticks, messages, mode shares, interventions, event counts


def test_bad_input_is_refused_in_the_callers_process(tmp_path: Path) -> None:
    with pytest.raises(WriterError, match="cannot create the session file"):
        SessionWriterProcess(tmp_path / "missing" / "x.mcap", {})
    writer = SessionWriterProcess(tmp_path / "ok.mcap", {})
    ticks = list(synthetic_ticks(3))
    writer.write(ticks[1])
    with pytest.raises(ValueError, match="strictly increase"):
        writer.write(ticks[0])
    writer.close()
    with pytest.raises(WriterError, match="closed"):
        writer.write(ticks[2])


PRODUCER = textwrap.dedent(
    """
    import sys, time
    from recorder.synthetic import synthetic_ticks
    from recorder.writer_process import SessionWriterProcess

    if __name__ == "__main__":
        writer = SessionWriterProcess(sys.argv[1], {"session_name": "crash"})
        print(writer._process.pid, flush=True)
        t0 = time.monotonic()
        for k, tick in enumerate(synthetic_ticks(10**6, start_ns=time.time_ns())):
            delay = t0 + k * 0.02 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            writer.write(tick)
            print(tick.index, flush=True)
    """
)


def _start_producer(tmp_path: Path) -> tuple[subprocess.Popen[str], int, Path]:
    script, path = tmp_path / "producer.py", tmp_path / "crash.mcap"
    script.write_text(PRODUCER)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path)], stdout=subprocess.PIPE, text=True, env=env
    )
    assert proc.stdout is not None
    writer_pid = int(proc.stdout.readline())
    return proc, writer_pid, path


def _read_until(proc: subprocess.Popen[str], index: int) -> int:
    assert proc.stdout is not None
    last, deadline = -1, time.monotonic() + 60
    for line in proc.stdout:
        last = int(line)
        if last >= index or time.monotonic() > deadline:
            break
    return last


@pytest.mark.slow
def test_sigkill_of_the_producer_leaves_a_complete_file(tmp_path: Path) -> None:
    proc, writer_pid, path = _start_producer(tmp_path)
    last = _read_until(proc, 150)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert last >= 150
    # the writer process reads the end of its pipe and closes the file properly: summary and all
    assert wait_until(lambda: not _alive(writer_pid), 20.0)
    summary = read_summary(path)
    assert summary.metadata["session_name"] == "crash"
    arrays = read_session(path, strict=True)
    assert not arrays.truncated
    assert last - int(arrays.index[-1]) <= 5, "only what was still queued in the producer may be lost"


@pytest.mark.slow
def test_sigkill_of_the_writer_process_is_an_error_and_the_file_recovers(tmp_path: Path) -> None:
    proc, writer_pid, path = _start_producer(tmp_path)
    try:
        last = _read_until(proc, 150)
        os.kill(writer_pid, signal.SIGKILL)
        _read_until(proc, last + 100)  # the producer's next writes fail
        assert proc.wait(timeout=20) != 0
    finally:
        if proc.poll() is None:
            proc.kill()
    report = recover(path, tmp_path / "recovered.mcap")
    kept_to = int(read_session(tmp_path / "recovered.mcap").index[-1])
    assert report.ticks > 0 and last - kept_to <= 60  # about a second: the last flush


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").exists() and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"


def test_without_a_thread_the_writer_writes_ticks_at_once(tmp_path: Path) -> None:
    ticks = list(synthetic_ticks(200, seed=4))
    writer = SessionWriter(tmp_path / "inline.mcap", {"session_name": "inline"}, background=False)
    for tick in ticks:
        writer.write(tick)
    assert writer.queue_depth == 0 and writer.ticks_written == 200
    assert writer.close().ticks == 200
    assert len(read_session(tmp_path / "inline.mcap")) == 200
