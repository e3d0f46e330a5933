"""A pseudo-terminal reachable at a stable path: what an emulated device plugs into.

``os.openpty`` gives a new ``/dev/pts/N`` each time, so the emulator points a symbolic link (the
"port" the app is configured with, like a udev ``/dev/serial/by-id/...`` name) at the current one.
``unplug()`` closes the terminal and removes the link, as pulling the USB cable removes the device;
``plug()`` makes a new terminal and points the link at it, so a driver that retries the same path
finds the device again.
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
import tty
from pathlib import Path


class PtyLink:
    def __init__(self, link: str | os.PathLike[str]) -> None:
        self.link = Path(link)
        self._master: int | None = None
        self._slave: int | None = None
        self._lock = threading.RLock()
        """Unplugging from one thread while another writes must not write to a closed (or reused) fd."""
        self.dropped = 0
        """Bytes not written because nobody read them (a device's buffer overflows the same way)."""
        self.plug()

    @property
    def plugged(self) -> bool:
        return self._master is not None

    @property
    def fd(self) -> int:
        """The device side's file descriptor (read what the host wrote, write what it should read)."""
        if self._master is None:
            raise OSError(errno.ENODEV, "the emulated device is unplugged")
        return self._master

    def plug(self) -> None:
        with self._lock:
            self._plug()

    def _plug(self) -> None:
        if self._master is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)  # bytes pass as they are: no echo, no line editing, no newline conversion
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        temporary = self.link.with_name(self.link.name + ".new")
        with contextlib.suppress(FileNotFoundError):
            temporary.unlink()
        temporary.symlink_to(os.ttyname(slave))
        os.replace(temporary, self.link)

    def unplug(self) -> None:
        with self._lock:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
            for fd in (self._master, self._slave):
                if fd is not None:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = None

    def write(self, data: bytes) -> None:
        with self._lock:
            if self._master is None:
                self.dropped += len(data)
                return
            try:
                written = os.write(self._master, data)
            except OSError:  # the buffer is full (nobody reads), or the host side hung up
                written = 0
            self.dropped += len(data) - written

    def read(self, size: int = 4096) -> bytes:
        """What the host sent (empty when nothing is waiting)."""
        with self._lock:
            if self._master is None:
                return b""
            try:
                return os.read(self._master, size)
            except OSError:
                return b""

    def close(self) -> None:
        self.unplug()


__all__ = ["PtyLink"]
