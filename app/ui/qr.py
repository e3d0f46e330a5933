"""A QR code of an address, for the terminal and for the UI, so a phone opens the teleop page by camera.

The encoding is `segno <https://pypi.org/project/segno/>`_'s: pure Python with no dependencies of its
own (no Pillow, no C library), maintained, and it implements the whole standard (every version and
error level, the mask choice), so followme only decides how the modules are drawn. ``qrcode``, the
other common choice, needs Pillow for images and draws the terminal with full blocks two characters
wide; segno gives the bare matrix, which is all that both renderings below need.

One :class:`QrCode` (the matrix with its quiet zone) feeds both:

- :meth:`QrCode.terminal_lines`: Unicode half blocks, two module rows a character row (``▀ ▄ █`` and
  a space), so the code is square in a terminal's 1:2 cells and about 25 rows high for a URL with a
  token. A scanner needs dark modules on light ground with a light quiet zone of 4 modules, which a
  dark terminal would invert: with ``color`` the lines say black ink on a bright white ground
  (ANSI 30;107), which reads the same on a dark or a light terminal.
- :meth:`QrCode.svg` / :meth:`QrCode.svg_data_uri`: the same modules as an SVG with its own white
  ground, for an ``<img>`` in the UI's panel (inline, nothing fetched).
"""

from __future__ import annotations

import base64
import os
from dataclasses import dataclass
from typing import TextIO

import segno

QUIET_ZONE = 4
"""Light modules around the code: the standard's minimum, without which scanners miss it."""
_INK_ON_PAPER = "\x1b[30;107m"
_RESET = "\x1b[0m"
_HALF_BLOCKS = {(False, False): " ", (True, False): "▀", (False, True): "▄", (True, True): "█"}


@dataclass(frozen=True)
class QrCode:
    """The modules of one QR code, quiet zone included: ``rows[y][x]`` is ``True`` where dark."""

    text: str
    rows: tuple[tuple[bool, ...], ...]
    version: int
    error: str

    @classmethod
    def of(cls, text: str) -> QrCode:
        """Encode ``text`` at error level M or better (segno raises the level while the size allows)."""
        code = segno.make_qr(text, error="m")
        rows = tuple(tuple(bool(m) for m in row) for row in code.matrix_iter(scale=1, border=QUIET_ZONE))
        return cls(text, rows, int(code.version), str(code.error))

    @property
    def size(self) -> int:
        """Modules a side, quiet zone included."""
        return len(self.rows)

    def terminal_lines(self, *, color: bool) -> list[str]:
        """The code as half-block lines, top to bottom (the last row pairs with a light one)."""
        light = (False,) * self.size
        lines = []
        for y in range(0, self.size, 2):
            top = self.rows[y]
            bottom = self.rows[y + 1] if y + 1 < self.size else light
            text = "".join(_HALF_BLOCKS[pair] for pair in zip(top, bottom, strict=True))
            lines.append(f"{_INK_ON_PAPER}{text}{_RESET}" if color else text)
        return lines

    def svg(self, *, scale: int = 4) -> str:
        """The same modules as an SVG on white, ``scale`` pixels a module (each dark run one rectangle)."""
        runs = []
        for y, row in enumerate(self.rows):
            x = 0
            while x < self.size:
                if not row[x]:
                    x += 1
                    continue
                start = x
                while x < self.size and row[x]:
                    x += 1
                runs.append(f"M{start} {y}h{x - start}v1h-{x - start}z")
        side = self.size * scale
        return (
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{side}" height="{side}" '
            f'viewBox="0 0 {self.size} {self.size}" shape-rendering="crispEdges">'
            f'<rect width="{self.size}" height="{self.size}" fill="#fff"/>'
            f'<path fill="#000" d="{"".join(runs)}"/></svg>'
        )

    def svg_data_uri(self, *, scale: int = 4) -> str:
        """:meth:`svg` as a ``data:`` URI, for an ``<img>`` (inline: nothing is fetched)."""
        return "data:image/svg+xml;base64," + base64.b64encode(self.svg(scale=scale).encode()).decode()


def wants_color(stream: TextIO) -> bool:
    """Colour for a terminal, unless ``NO_COLOR`` is set or ``TERM=dumb``; never for a file or pipe."""
    if os.environ.get("NO_COLOR") or os.environ.get("TERM") == "dumb":
        return False
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


def rows_from_terminal(lines: list[str]) -> list[list[bool]]:
    """The module rows drawn by :meth:`QrCode.terminal_lines` (colour codes ignored), back again: how a
    test checks that what was printed is the code (and what it rasterizes for a decoder)."""
    top = {char: pair[0] for pair, char in _HALF_BLOCKS.items()}
    bottom = {char: pair[1] for pair, char in _HALF_BLOCKS.items()}
    rows: list[list[bool]] = []
    for line in lines:
        text = line.replace(_INK_ON_PAPER, "").replace(_RESET, "")
        rows.append([top[c] for c in text])
        rows.append([bottom[c] for c in text])
    return rows


__all__ = ["QUIET_ZONE", "QrCode", "rows_from_terminal", "wants_color"]
