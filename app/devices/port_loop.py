"""The reconnect loop every serial driver runs: open the port, serve it until it fails, wait, again.

Whatever goes wrong inside (the port vanishes, the device resets, a parser meets input it cannot
handle) closes the port, clears ``connected`` and retries after ``reconnect_s``: a driver thread
never dies while the app runs, and the loop sees a stale device (and stops the chair) in the meantime.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import serial

log = logging.getLogger(__name__)

MIN_RECONNECT_S = 0.05
"""A shorter retry would spin on a missing port and compete with the loop for the interpreter."""


def serve_port(
    port: str,
    baud: int,
    serve: Callable[[serial.Serial], None],
    *,
    stop: threading.Event,
    connected: threading.Event,
    reconnect_s: float,
    on_error: Callable[[str], None] = lambda _: None,
    write_timeout: float | None = None,
) -> int:
    """Run until ``stop`` is set; returns how many times the port was opened."""
    opened = 0
    wait = max(reconnect_s, MIN_RECONNECT_S)
    while not stop.is_set():
        try:
            with serial.Serial(port, baud, timeout=0.05, write_timeout=write_timeout) as handle:
                opened += 1
                connected.set()
                log.info("%s connected", port)
                serve(handle)
        except (serial.SerialException, OSError, ValueError) as exc:
            on_error(str(exc))
        except Exception as exc:  # a bug or hostile input must not end the driver: log, retry
            log.exception("%s: unexpected error, reopening the port", port)
            on_error(f"{type(exc).__name__}: {exc}")
        finally:
            connected.clear()
        if not stop.is_set():
            stop.wait(wait)
    return opened


__all__ = ["MIN_RECONNECT_S", "serve_port"]
