"""Bad input gets an error that names the file and the problem; writer-thread errors are not swallowed."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import pytest
from mcap.writer import Writer

from recorder.errors import (
    NotASessionError,
    NotMcapError,
    SessionError,
    TruncatedSessionError,
    WriterError,
)
from recorder.info import session_info
from recorder.model import TickFlag
from recorder.reader import read_attachment, read_session, read_summary
from recorder.recover import recover
from recorder.synthetic import synthetic_ticks
from recorder.writer import SessionWriter


@pytest.mark.parametrize("reader", [read_summary, read_session, session_info])
def test_not_mcap(tmp_path: Path, reader: object) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("these are not the bytes you are looking for\n")
    with pytest.raises(NotMcapError, match="not an MCAP file") as err:
        reader(path)  # type: ignore[operator]
    assert str(path) in str(err.value) and err.value.path == str(path)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(NotMcapError, match="empty"):
        reader(empty)  # type: ignore[operator]


def test_recover_of_not_mcap_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"GIF89a...")
    with pytest.raises(NotMcapError):
        recover(path, tmp_path / "y.mcap")
    assert not (tmp_path / "y.mcap").exists()
    with pytest.raises(FileNotFoundError):
        recover(tmp_path / "missing.mcap", tmp_path / "z.mcap")


def _plain_mcap(path: Path, metadata: dict[str, str] | None, topic: str) -> None:
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        channel = writer.register_channel(topic, "cdr", schema)
        if metadata is not None:
            writer.add_metadata("followme.session", metadata)
        writer.add_message(channel, 1, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", 1)
        writer.finish()  # type: ignore[no-untyped-call]


@pytest.mark.parametrize("reader", [read_summary, read_session, session_info])
def test_mcap_that_is_not_a_session(tmp_path: Path, reader: object) -> None:
    path = tmp_path / "other.mcap"
    _plain_mcap(path, None, "/chatter")
    with pytest.raises(NotASessionError, match=r"followme\.session"):
        reader(path)  # type: ignore[operator]
    no_ticks = tmp_path / "noticks.mcap"
    _plain_mcap(no_ticks, {"format_version": "1"}, "/chatter")
    with pytest.raises(NotASessionError, match="/followme/tick"):
        reader(no_ticks)  # type: ignore[operator]


def test_wrong_type_on_a_session_topic(tmp_path: Path) -> None:
    path = tmp_path / "wrongtype.mcap"
    _plain_mcap(path, {"format_version": "1"}, "/followme/tick")
    with pytest.raises(NotASessionError, match="std_msgs/msg/String"):
        read_session(path)


def test_truncated_errors_suggest_recover(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"
    with SessionWriter(path, {}) as writer:
        for tick in synthetic_ticks(200):
            writer.write(tick)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-100])
    for reader in (read_summary, session_info):
        with pytest.raises(TruncatedSessionError) as err:
            reader(cut)
        assert f"followme recover {cut}" in str(err.value) and "footer" in str(err.value)


def test_writer_thread_error_surfaces_and_earlier_ticks_are_kept(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    ticks = list(synthetic_ticks(50))
    writer = SessionWriter(path, {})
    for tick in ticks[:40]:
        writer.write(tick)
    # flags that do not fit the uint32 field: serialization fails on the writer thread, not in write()
    bad = dataclasses.replace(ticks[40], flags=TickFlag(2**40))
    writer.write(bad)
    deadline = time.monotonic() + 10
    while writer.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert writer.error is not None
    with pytest.raises(WriterError, match="writer thread failed after 40 ticks") as err:
        writer.write(ticks[41])
    assert str(path) in str(err.value) and err.value.__cause__ is writer.error
    with pytest.raises(WriterError):
        writer.close()
    with pytest.raises(WriterError):
        writer.add_metadata("x", {})
    report = recover(path, tmp_path / "saved.mcap")
    assert report.ticks == 40  # what the thread had written before the error is on disk


def test_writer_refuses_an_existing_file_and_bad_paths(tmp_path: Path) -> None:
    path = tmp_path / "exists.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(WriterError, match="cannot create") as err:
        SessionWriter(path, {})
    assert str(path) in str(err.value)
    assert path.read_bytes() == b"precious"
    with pytest.raises(WriterError, match="cannot create"):
        SessionWriter(tmp_path / "no" / "such" / "dir.mcap", {})


def test_writer_rejects_misuse(tmp_path: Path) -> None:
    ticks = list(synthetic_ticks(3))
    writer = SessionWriter(tmp_path / "m.mcap", {})
    writer.write(ticks[1])
    with pytest.raises(ValueError, match="strictly increase"):
        writer.write(ticks[0])
    with pytest.raises(ValueError, match="strictly increase"):
        writer.write(ticks[1])
    with pytest.raises(ValueError):
        writer.add_metadata("", {})
    with pytest.raises(TypeError):
        writer.add_metadata("n", {"k": 1})  # type: ignore[dict-item]
    with pytest.raises(ValueError):
        writer.add_attachment("", b"")
    with pytest.raises(ValueError):
        SessionWriter(tmp_path / "f.mcap", {}, flush_interval_s=0)
    writer.close()
    with pytest.raises(WriterError, match="closed"):
        writer.write(ticks[2])
    assert read_summary(tmp_path / "m.mcap").tick_count == 1


def test_missing_attachment_is_named(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    SessionWriter(path, {}).close()
    with pytest.raises(SessionError, match=r"no attachment named 'policy\.pt'"):
        read_attachment(path, "policy.pt")


def test_missing_file_is_the_os_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        read_summary(tmp_path / "nope.mcap")
