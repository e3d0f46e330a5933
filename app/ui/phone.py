"""The "Open on a phone" panel: a QR code of the teleop page's address, and the address in words.

Whoever sees the UI already holds its token (the UI needs it), so showing the address with the token
here gives nobody anything new; it saves typing a 22-character token on a phone. Off the loopback
interface the folder is open (a tablet is why the server was put on the network); on loopback it is
closed and says how to serve the network, since a phone cannot open this machine's 127.0.0.1.
"""

from __future__ import annotations

import html

import viser

from app.ui.addresses import ServedAddress
from app.ui.qr import QrCode

QR_ALT = "QR code of the teleop page's address"


def phone_html(address: ServedAddress, code: QrCode, *, scale: int = 4) -> str:
    """The panel's content: the code beside the address it encodes."""
    link = html.escape(address.teleop, quote=True)
    if address.where == "loopback":
        note = (
            "This UI serves this machine only. For a phone or tablet on the same network, start "
            "followme with <code>--host 0.0.0.0</code>: this code then opens the teleop page there."
        )
    else:
        note = f"Scan with a phone on the same network ({html.escape(address.where)}) to drive from it."
    side = code.size * scale
    return (
        '<div style="display:flex;gap:12px;align-items:flex-start;font-size:0.85em">'
        f'<img src="{code.svg_data_uri(scale=scale)}" width="{side}" height="{side}" alt="{QR_ALT}" '
        'style="flex:none;image-rendering:pixelated">'
        f'<div style="min-width:0"><p style="margin:0 0 6px">{note}</p>'
        f'<a href="{link}" target="_blank" rel="noopener" style="word-break:break-all">{link}</a></div>'
        "</div>"
    )


class PhonePanel:
    """A folder that shows :func:`phone_html` once the server's address (its port) is known."""

    def __init__(self, server: viser.ViserServer, *, open_: bool) -> None:
        self.folder = server.gui.add_folder("Open on a phone", expand_by_default=open_)
        with self.folder:
            self.html = server.gui.add_html("<p>Waiting for the server's address…</p>")
        self.code: QrCode | None = None

    def show(self, address: ServedAddress) -> None:
        self.code = QrCode.of(address.teleop)
        self.html.content = phone_html(address, self.code)


__all__ = ["QR_ALT", "PhonePanel", "phone_html"]
