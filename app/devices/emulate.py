"""Emulated radios: the simulator's world, measured by its radio models, sent as a real device would.

:class:`RadioEmulator` runs a :class:`~app.sim.world.SimWorld` on the wall clock and writes each new
sample of radio 1 and radio 2 to its own pseudo-terminal in the chosen device's format, so the app's
serial drivers, and the tests, run against real serial I/O (``followme emulate``). The chair in the
emulated world stands still unless something commands it (:meth:`RadioEmulator.command`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from pathlib import Path

from app.devices.formats import RadioFormat
from app.devices.pty_link import PtyLink
from app.sim.world import SimConfig, SimWorld
from recorder.model import Command

STEP_S = 0.005
"""How often the emulator looks for new samples (the radios sample at their own rate, ~50 Hz)."""


class RadioEmulator:
    def __init__(
        self, device: RadioFormat, links: Sequence[str | Path], sim: SimConfig | None = None
    ) -> None:
        if len(links) != 2:
            raise ValueError("two radios, two links: radio 1 and radio 2")
        self.device = device
        self.world = SimWorld(sim or SimConfig())
        self.ports = (PtyLink(links[0]), PtyLink(links[1]))
        self.sent = [0, 0]
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last = [0, 0]

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="followme-emulator", daemon=True)
        self._thread.start()

    def command(self, command: Command) -> None:
        with self._lock:
            self.world.command(command)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for port in self.ports:
            port.close()

    def _run(self) -> None:
        started = time.monotonic()
        while not self._stop.wait(STEP_S):
            now = time.monotonic() - started
            with self._lock:
                observation = self.world.observe(now)
            for k, (reading, port) in enumerate(zip(observation.radios, self.ports, strict=True)):
                if not reading.range_valid or reading.stamp_ns == self._last[k]:
                    continue  # a lost sample: the device sends nothing
                self._last[k] = reading.stamp_ns
                aoa = reading.aoa_rad if reading.aoa_valid else float("nan")
                port.write(self.device.encode(self.sent[k], reading.range_m, aoa))
                self.sent[k] += 1


__all__ = ["RadioEmulator"]
