"""The motor controller protocol and its driver, against the emulated controller on a real
pseudo-terminal: commands drive the chair and are acknowledged with wheel speeds, the controller's
own timeout stops the chair when the host goes quiet, the driver reconnects after an unplug, and the
chair's joystick arrives as a human command."""

from __future__ import annotations

import random
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.devices import base_protocol as proto
from app.devices.emulate import ChairEmulator
from app.devices.serial_base import BasePortConfig, ChairJoystick, SerialBase
from recorder.model import Command, Observation
from tests.live_helpers import wait_until

Chair = tuple[ChairEmulator, SerialBase]


def test_sentences_round_trip_and_a_bad_checksum_is_refused() -> None:
    raw = proto.command_sentence(70000, 0.8125, -0.25).decode()
    assert raw == f"$FMV,4464,812,-250*{proto.checksum('FMV,4464,812,-250')}\r\n"
    found = proto.parse_sentence(raw)
    assert found.kind == "V" and found.fields == ("4464", "812", "-250")
    with pytest.raises(proto.SentenceParseError, match="checksum"):
        proto.parse_sentence(raw.replace("812", "813"))
    assert proto.newer(1, 65535) and proto.newer(10, 9) and not proto.newer(9, 10) and not proto.newer(5, 5)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=80))
def test_any_line_parses_or_is_refused_never_crashes(data: bytes) -> None:
    line = data.decode("latin-1")
    try:
        found = proto.parse_sentence(line)
    except proto.SentenceParseError:
        return
    assert line.strip().startswith("$FM")
    assert len(found.kind) == 1


def test_one_flipped_bit_in_a_sentence_is_always_caught() -> None:
    rng = random.Random(3)
    for _ in range(2000):
        raw = bytearray(
            proto.command_sentence(rng.randrange(1 << 16), rng.uniform(-1, 1), rng.uniform(-1, 1))
        )
        at = rng.randrange(1, len(raw) - 2)  # anything between "$" and the line end
        raw[at] ^= 1 << rng.randrange(7)
        with pytest.raises(proto.SentenceParseError):
            proto.parse_sentence(raw.decode("latin-1"))


@pytest.fixture
def chair(tmp_path: Path) -> Iterator[Chair]:
    emulator = ChairEmulator(base_link=tmp_path / "base")
    emulator.start()
    base = SerialBase(BasePortConfig(str(tmp_path / "base"), reconnect_s=0.1))
    assert base.connected.wait(3.0)
    yield emulator, base
    base.close()
    emulator.close()


def _drive(base: SerialBase, command: Command, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        base.apply(command, 0.0)
        time.sleep(0.02)


@pytest.mark.slow
def test_commands_drive_the_chair_and_come_back_as_measured_wheel_speeds(chair: Chair) -> None:
    emulator, base = chair
    _drive(base, Command(0.6, 0.3), 1.5)
    assert emulator.commands > 50 and emulator.world.chair.v == pytest.approx(0.6, abs=0.05)
    health = base.health()
    assert health["connected"] and health["firmware"].startswith("1,followme-emulator")
    assert health["measured_v"] == pytest.approx(0.6, abs=0.05)
    assert health["measured_omega"] == pytest.approx(0.3, abs=0.05)
    assert health["status"] == 0 and health["last_ack_age_s"] < 0.1
    assert health["ack_p50_ms"] is not None and health["ack_p50_ms"] < 50
    assert base.stats.bad == 0


@pytest.mark.slow
def test_when_the_host_goes_quiet_the_controller_stops_the_chair_itself(chair: Chair) -> None:
    emulator, base = chair
    _drive(base, Command(0.8, 0.0), 1.0)
    assert emulator.world.chair.v > 0.5
    time.sleep(0.25 + 1.0)  # nothing sent: the timeout (0.2 s), then the chair brakes
    assert emulator.timeouts == 1
    assert emulator.world.chair.v == pytest.approx(0.0, abs=0.02)


@pytest.mark.slow
def test_the_driver_reconnects_after_an_unplug_and_the_chair_timed_out_meanwhile(chair: Chair) -> None:
    emulator, base = chair
    _drive(base, Command(0.5, 0.0), 0.5)
    assert emulator.base_port is not None
    emulator.base_port.unplug()
    assert wait_until(lambda: not base.connected.is_set(), 2.0)
    _drive(base, Command(0.5, 0.0), 0.5)  # sent into nothing: counted, never blocking the loop
    assert base.dropped > 0
    assert wait_until(lambda: emulator.timeouts >= 1, 2.0)
    emulator.base_port.plug()
    assert wait_until(lambda: base.connects >= 2, 3.0)
    _drive(base, Command(0.5, 0.0), 1.0)
    assert emulator.world.chair.v == pytest.approx(0.5, abs=0.05)


@pytest.mark.slow
def test_the_chairs_joystick_is_a_human_command_source(chair: Chair) -> None:
    emulator, base = chair
    joystick = ChairJoystick(base)
    assert joystick.latest(0.0, Observation()) is None
    emulator.joystick = (0.5, -0.25)
    assert wait_until(lambda: joystick.latest(0.0, Observation()) is not None, 2.0)
    found = joystick.latest(10.0, Observation())
    assert found is not None and found.source == "chair joystick"
    assert found.command == Command(0.5 * 0.8, -0.25 * 1.0)
    assert 9.9 < found.received_s <= 10.0
    emulator.joystick = (0.01, 0.0)  # inside the dead zone: the hand is off the stick
    assert wait_until(lambda: joystick.latest(0.0, Observation()) is None, 2.0)


@pytest.mark.slow
def test_a_restarted_host_is_obeyed_after_the_timeout_and_told_so(tmp_path: Path) -> None:
    emulator = ChairEmulator(base_link=tmp_path / "base")
    emulator.start()
    first = SerialBase(BasePortConfig(str(tmp_path / "base"), reconnect_s=0.1))
    try:
        assert first.connected.wait(3.0)
        for _ in range(3000):  # the old host's sequence is far ahead of where a new one starts
            first.apply(Command(0.0, 0.0), 0.0)
        _drive(first, Command(0.4, 0.0), 0.5)
    finally:
        first._stop.set()  # the host dies without a word: no last stop sent
        first._thread.join(timeout=2.0)
    time.sleep(0.4)  # the controller's own timeout
    assert emulator.timeouts == 1 and emulator.world.chair.v < 0.4
    second = SerialBase(BasePortConfig(str(tmp_path / "base"), reconnect_s=0.1))
    try:
        assert second.connected.wait(3.0)
        before = emulator.commands
        _drive(second, Command(0.5, 0.0), 1.0)  # its sequence restarts at 1: obeyed all the same
        assert emulator.commands > before + 30 and emulator.world.chair.v == pytest.approx(0.5, abs=0.05)
        assert second.firmware.startswith("1,")  # hello again after the timeout
    finally:
        second.close()
        emulator.close()


@pytest.mark.slow
def test_heartbeats_hold_the_chair_and_old_commands_feed_no_watchdog(chair: Chair) -> None:
    emulator, base = chair
    _drive(base, Command(0.6, 0.0), 1.0)
    assert emulator.base_port is not None
    for _ in range(50):  # heartbeats only: the host is alive and wants the chair still
        emulator_port = base._port
        assert emulator_port is not None
        emulator_port.write(proto.heartbeat_sentence(base._seq))
        time.sleep(0.02)
    assert emulator.world.chair.v == pytest.approx(0.0, abs=0.05) and emulator.timeouts == 0
    stale = proto.command_sentence(base._seq - 10, 0.9, 0.0)  # an old command, arriving late
    for _ in range(20):
        base._port.write(stale)  # type: ignore[union-attr]
        time.sleep(0.02)
    # Ignored, they did not keep the controller from timing out. (After a timeout any sequence is taken,
    # as a restarted host's would be, so the first stale one then counts once and it times out again.)
    assert emulator.timeouts >= 1
    assert emulator.base_stats.reasons.get("old_sequence", 0) >= 10
    _drive(base, Command(0.3, 0.0), 0.5)
    assert base.report is not None and base.report.status == 0  # the timeout was said once, then cleared


@pytest.mark.slow
def test_the_chairs_estop_button_reaches_the_host_and_a_wild_joystick_is_refused(chair: Chair) -> None:
    emulator, base = chair
    pressed: list[str] = []
    base.on_estop = pressed.append
    _drive(base, Command(0.5, 0.0), 0.5)
    emulator.estop_pressed = True
    _drive(base, Command(0.5, 0.0), 1.5)  # the host keeps asking; the chair brakes to a stop all the same
    assert pressed == ["the chair's e-stop button"]  # once, on the press
    assert emulator.world.chair.v == pytest.approx(0.0, abs=0.02)
    assert base.report is not None and base.report.status & proto.STATUS_ESTOP
    base._sentence(proto.sentence("J", 3000, 0, 0).decode(), time.monotonic_ns())  # a 12-bit ADC read as 10
    assert base.stats.reasons.get("joystick_out_of_range") == 1 and base.joystick is None
