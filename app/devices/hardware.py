"""The serial devices of one live chair, opened from its hardware file."""

from __future__ import annotations

import os

from app.devices.config import HardwareConfig, load_hardware_config
from app.devices.serial_base import ChairJoystick, SerialBase
from app.devices.uwb_source import SerialUwbSource


class Hardware:
    """Radios, motor controller and joystick as the live config asks for them; ``close()`` them."""

    def __init__(self, config: HardwareConfig, *, radios: bool, base: bool) -> None:
        self.config = config
        self.uwb = SerialUwbSource(config.radios) if radios else None
        if base and config.base is None:
            raise ValueError(f"{config.path}: --base serial needs a [base] table with the controller's port")
        self.base = SerialBase(config.base) if base and config.base is not None else None
        self.joystick = ChairJoystick(self.base) if self.base is not None and config.joystick else None

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, radios: bool, base: bool) -> Hardware:
        """Read the hardware file and open what is asked for (raises ``HardwareConfigError``)."""
        return cls(load_hardware_config(path), radios=radios, base=base)

    def close(self) -> None:
        if self.uwb is not None:
            self.uwb.close()
        if self.base is not None:
            self.base.close()


__all__ = ["Hardware"]
