"""The browser operator: who may drive, what the driver last commanded, and when it arrived.

:class:`TeleopHub` is the :class:`~app.core.ports.HumanSource` behind every browser. It knows nothing of
sockets (the gateway, :mod:`app.ui.gateway`, feeds it parsed messages), so its rules are tested
directly:

- **One driver at a time.** The first client that sends a command while nobody drives takes the
  control lock; the others' commands are refused, and they see who drives. ``take_control`` hands the
  lock over on purpose (the page asks for confirmation first). A driver that disconnects frees it.
- **A deadman, not a dead hand.** A command counts only while the page reports something held (a
  drive key, a finger on the joystick, the gamepad's deadman button). Releasing it, or the driver
  going away, clears the command at once, so the loop's watchdog stops the chair on its next tick;
  silence (a lost network, a hidden tab) stops it within the watchdog's 250 ms. The page's own
  behaviour is not trusted for any of this.
- **In order only.** Each command carries the page's sequence number; an older or repeated one is
  ignored, so a delayed packet can never re-apply a stale command.

Times: the hub stamps each command with ``time.monotonic()`` on receipt and converts to the loop
clock's seconds when the loop asks (``received_s = now_s - age``), so any clock works.

The hub decides; :class:`RemoteOperator` is what the loop reads. A live chair runs its loop in a
process of its own (:mod:`app.core.process`) while the browsers connect to the UI process, so the
UI's hub reports every change of what it holds (``on_change``, a :class:`HeldCommand`) and the core's
``RemoteOperator`` keeps the latest. ``CLOCK_MONOTONIC`` is one clock for every process of the
machine, so the receipt time keeps its meaning across the boundary: a UI that dies or hangs stops
sending, the held command ages, and the loop's watchdog stops the chair 250 ms after the last one.
In one process (tests, embedding) the hub feeds its own ``RemoteOperator`` the same way.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from app.core.ports import HumanInput
from recorder.model import Command, Observation


@dataclass(frozen=True, slots=True)
class TeleopClient:
    """One connected browser."""

    client_id: int
    name: str
    address: str
    connected_at: float
    """``time.time()`` when it connected."""


@dataclass(frozen=True, slots=True)
class CommandReply:
    """What the hub made of one command message."""

    accepted: bool
    reason: str = ""
    """Why it was refused: ``"not-driver"``, ``"stale-seq"`` or ``"bad-value"``."""


@dataclass(frozen=True, slots=True)
class HeldCommand:
    """What the driver holds now: their latest command, when it arrived, and who they are."""

    v: float
    omega: float
    received_mono: float
    """``time.monotonic()`` at receipt (the same clock in every process of the machine)."""
    seq: int
    driver: str

    def as_input(self, now_s: float, monotonic_now: float) -> HumanInput:
        """This command for the loop: its receipt time converted to the loop clock's ``now_s``."""
        age = max(0.0, monotonic_now - self.received_mono)
        return HumanInput(Command(self.v, self.omega), now_s - age, f"browser:{self.driver}")


class RemoteOperator:
    """The :class:`~app.core.ports.HumanSource` of the browsers: the held command a hub reported."""

    def __init__(self, monotonic: Callable[[], float] = time.monotonic) -> None:
        self._monotonic = monotonic
        self._held: HeldCommand | None = None

    def hold(self, held: HeldCommand | None) -> None:
        """The hub's latest (``None``: nothing held, the watchdog stops the chair on the next tick)."""
        self._held = held  # one reference swap: safe from any thread

    @property
    def held(self) -> HeldCommand | None:
        return self._held

    def latest(self, now_s: float, observation: Observation) -> HumanInput | None:
        held = self._held
        return held.as_input(now_s, self._monotonic()) if held is not None else None


class TeleopHub:
    """Control lock and latest command of the browser operators. Every method is thread-safe."""

    def __init__(
        self,
        *,
        v_limit: float = 1.2,
        omega_limit: float = 1.5,
        on_estop: Callable[[str], None] | None = None,
        on_change: Callable[[HeldCommand | None], None] | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        """``on_change`` hears every change of the held command (called outside the hub's lock)."""
        self.v_limit = v_limit
        self.omega_limit = omega_limit
        self._on_estop = on_estop
        self._on_change = on_change
        self._monotonic = monotonic
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._clients: dict[int, TeleopClient] = {}
        self._driver: int | None = None
        self._latest: HeldCommand | None = None
        self._last_seq: dict[int, int] = {}

    # -- clients and the control lock ---------------------------------------------------------------

    def connect(self, name: str, address: str = "") -> TeleopClient:
        with self._lock:
            client = TeleopClient(next(self._ids), name.strip()[:40] or "browser", address, time.time())
            self._clients[client.client_id] = client
            return client

    def disconnect(self, client_id: int) -> None:
        with self._lock:
            self._clients.pop(client_id, None)
            self._last_seq.pop(client_id, None)
            if self._driver == client_id:
                self._driver = None
                self._latest = None
        self._report()

    def take_control(self, client_id: int) -> bool:
        """Make ``client_id`` the driver (confirmed on the page). The previous driver's command ends."""
        with self._lock:
            if client_id not in self._clients:
                return False
            if self._driver != client_id:
                self._driver = client_id
                self._latest = None
        self._report()
        return True

    def release_control(self, client_id: int) -> None:
        with self._lock:
            if self._driver == client_id:
                self._driver = None
                self._latest = None
        self._report()

    @property
    def driver(self) -> TeleopClient | None:
        with self._lock:
            return self._clients.get(self._driver) if self._driver is not None else None

    @property
    def clients(self) -> list[TeleopClient]:
        with self._lock:
            return list(self._clients.values())

    # -- commands -----------------------------------------------------------------------------------

    def command(self, client_id: int, seq: int, v: float, omega: float, deadman: bool) -> CommandReply:
        """One command message from a page. Takes the lock if nobody drives."""
        reply = self._command(client_id, seq, v, omega, deadman)
        if reply.accepted or reply.reason == "bad-value":
            self._report()
        return reply

    def _command(self, client_id: int, seq: int, v: float, omega: float, deadman: bool) -> CommandReply:
        now = self._monotonic()
        with self._lock:
            client = self._clients.get(client_id)
            if client is None:
                return CommandReply(False, "not-connected")
            if self._driver is None and deadman:
                self._driver = client_id
            if self._driver != client_id:
                return CommandReply(False, "not-driver")
            if seq <= self._last_seq.get(client_id, -1):
                return CommandReply(False, "stale-seq")
            self._last_seq[client_id] = seq
            if not deadman:
                self._latest = None  # let go: the watchdog stops the chair on the next tick
                return CommandReply(True)
            if not (math.isfinite(v) and math.isfinite(omega)):
                self._latest = None
                return CommandReply(False, "bad-value")
            v = min(max(v, -self.v_limit), self.v_limit)
            omega = min(max(omega, -self.omega_limit), self.omega_limit)
            self._latest = HeldCommand(v, omega, now, seq, client.name)
            return CommandReply(True)

    def _report(self) -> None:
        if self._on_change is not None:
            with self._lock:
                held = self._latest
            self._on_change(held)

    def estop(self, client_id: int) -> None:
        """Any client may stop the chair, driver or not."""
        with self._lock:
            client = self._clients.get(client_id)
        if self._on_estop is not None:
            self._on_estop(f"e-stop from {client.name if client else 'a browser'}")

    # -- the loop's side ----------------------------------------------------------------------------

    def latest(self, now_s: float, observation: Observation) -> HumanInput | None:
        """The driver's held command with its receipt time on the loop's clock, or ``None``."""
        with self._lock:
            latest = self._latest
            driver = self._clients.get(self._driver) if self._driver is not None else None
        if latest is None or driver is None:
            return None
        return latest.as_input(now_s, self._monotonic())

    def last_seq(self) -> int | None:
        """The sequence number of the command now held (``None``: none held)."""
        with self._lock:
            return self._latest.seq if self._latest is not None else None


__all__ = ["CommandReply", "HeldCommand", "RemoteOperator", "TeleopClient", "TeleopHub"]
