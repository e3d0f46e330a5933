"""The browser operator's rules: control lock, deadman, sequence order, limits and timing."""

from __future__ import annotations

import math

from app.core.teleop import TeleopHub
from recorder.model import Command, Observation


class FakeMonotonic:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_first_held_command_takes_the_lock_and_others_are_refused() -> None:
    hub = TeleopHub()
    a = hub.connect("tablet")
    b = hub.connect("phone")
    assert hub.driver != a
    assert hub.command(a.client_id, 1, 0.5, 0.1, deadman=True).accepted
    assert hub.driver == a
    refused = hub.command(b.client_id, 1, -0.2, 0.0, deadman=True)
    assert not refused.accepted and refused.reason == "not-driver"
    held = hub.latest(10.0, Observation())
    assert held is not None and held.command == Command(0.5, 0.1)
    assert held.source == "browser:tablet"


def test_a_released_deadman_does_not_take_the_lock() -> None:
    hub = TeleopHub()
    a = hub.connect("tablet")
    assert hub.command(a.client_id, 1, 0.0, 0.0, deadman=False).reason == "not-driver"
    assert hub.driver is None


def test_take_control_hands_over_and_drops_the_previous_command() -> None:
    hub = TeleopHub()
    a = hub.connect("tablet")
    b = hub.connect("phone")
    hub.command(a.client_id, 1, 0.5, 0.0, deadman=True)
    assert hub.take_control(b.client_id)
    assert hub.driver == b
    assert hub.latest(0.0, Observation()) is None  # a's command no longer drives
    assert not hub.command(a.client_id, 2, 0.5, 0.0, deadman=True).accepted
    assert hub.command(b.client_id, 1, 0.3, 0.0, deadman=True).accepted


def test_letting_go_clears_the_command_at_once() -> None:
    hub = TeleopHub()
    a = hub.connect("tablet")
    hub.command(a.client_id, 1, 0.5, 0.0, deadman=True)
    assert hub.command(a.client_id, 2, 0.5, 0.0, deadman=False).accepted
    assert hub.latest(0.0, Observation()) is None
    assert hub.driver == a  # still holds the lock, just not the stick


def test_disconnecting_driver_frees_the_lock_and_stops() -> None:
    hub = TeleopHub()
    a = hub.connect("tablet")
    b = hub.connect("phone")
    hub.command(a.client_id, 1, 0.5, 0.0, deadman=True)
    hub.disconnect(a.client_id)
    assert hub.driver is None
    assert hub.latest(0.0, Observation()) is None
    assert hub.command(b.client_id, 1, 0.2, 0.0, deadman=True).accepted


def test_old_or_repeated_sequence_numbers_are_ignored() -> None:
    hub = TeleopHub()
    a = hub.connect("tablet")
    hub.command(a.client_id, 5, 0.5, 0.0, deadman=True)
    assert hub.command(a.client_id, 5, 1.0, 0.0, deadman=True).reason == "stale-seq"
    assert hub.command(a.client_id, 3, 1.0, 0.0, deadman=True).reason == "stale-seq"
    held = hub.latest(0.0, Observation())
    assert held is not None and held.command.v == 0.5
    assert hub.last_seq() == 5


def test_non_finite_values_are_refused_and_clear_the_command() -> None:
    hub = TeleopHub()
    a = hub.connect("tablet")
    hub.command(a.client_id, 1, 0.5, 0.0, deadman=True)
    assert hub.command(a.client_id, 2, math.nan, 0.0, deadman=True).reason == "bad-value"
    assert hub.latest(0.0, Observation()) is None


def test_commands_are_clamped_to_the_limits() -> None:
    hub = TeleopHub(v_limit=1.0, omega_limit=0.5)
    a = hub.connect("tablet")
    hub.command(a.client_id, 1, 9.0, -9.0, deadman=True)
    held = hub.latest(0.0, Observation())
    assert held is not None and held.command == Command(1.0, -0.5)


def test_receipt_time_is_converted_to_the_loop_clock() -> None:
    clock = FakeMonotonic()
    hub = TeleopHub(monotonic=clock)
    a = hub.connect("tablet")
    hub.command(a.client_id, 1, 0.5, 0.0, deadman=True)
    clock.now += 0.3  # 300 ms of silence
    held = hub.latest(42.0, Observation())
    assert held is not None
    assert math.isclose(42.0 - held.received_s, 0.3)  # the loop sees a 300 ms old input: watchdog


def test_any_client_may_estop() -> None:
    reasons: list[str] = []
    hub = TeleopHub(on_estop=reasons.append)
    a = hub.connect("tablet")
    b = hub.connect("phone")
    hub.command(a.client_id, 1, 0.5, 0.0, deadman=True)
    hub.estop(b.client_id)
    assert reasons == ["e-stop from phone"]
