"""The addresses a browser on another device can open: this machine's LAN IPv4s, found with the stdlib.

A server bound to ``0.0.0.0`` answers on every interface, but a tablet needs one concrete address to
type or scan, so followme prints them all, as Jupyter does, one line each, with the interface they
belong to (a laptop's Wi-Fi beside a docker bridge: the operator picks the one the tablet shares).

Where the addresses come from, all standard library and none of it sends a packet:

- **the default route**: a UDP socket *connected* to a documentation address (``192.0.2.1``) is
  given, by the kernel's routing, the source address it would send from: the address of the
  interface that reaches the rest of the network, most likely the one a phone shares. It comes first.
- **every interface** (Linux): ``socket.if_nameindex()`` names them and the ``SIOCGIFADDR`` ioctl
  gives each one's IPv4 (its primary address; an interface without one is skipped).
- **the hostname**: ``getaddrinfo(gethostname())``, for other systems, and for names the two above
  miss.

Loopback addresses are never listed here (they are printed only when the server is bound to
loopback); link-local ones (``169.254.x.x``, a cable straight between two machines) come last.
"""

from __future__ import annotations

import contextlib
import ipaddress
import socket
import struct
import sys
from dataclasses import dataclass

_ROUTE_PROBE = ("192.0.2.1", 9)
"""TEST-NET-1 (RFC 5737): never a real host; connecting a UDP socket to it only asks for a route."""
_SIOCGIFADDR = 0x8915
"""Linux's ioctl for an interface's IPv4 address."""
ANY_HOSTS = frozenset({"", "0.0.0.0", "::"})
"""Bind addresses that mean "every interface"."""


@dataclass(frozen=True)
class LanAddress:
    """One IPv4 address of this machine and where it was found."""

    ip: str
    interface: str
    """The interface's name (``wlan0``), ``"default route"`` or ``"hostname"`` when nothing better."""


def is_loopback(host: str) -> bool:
    """``localhost`` or an address in ``127.0.0.0/8`` / ``::1``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _usable(ip: str) -> bool:
    try:
        address = ipaddress.IPv4Address(ip)
    except ValueError:
        return False
    return not (address.is_loopback or address.is_unspecified or address.is_multicast)


def default_route_ipv4() -> str | None:
    """The source address of this machine's default route, or ``None`` (no route: offline)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(_ROUTE_PROBE)
        except OSError:
            return None
        ip = str(probe.getsockname()[0])
    return ip if _usable(ip) else None


def interface_ipv4s() -> list[LanAddress]:
    """Each network interface's IPv4 address, in the kernel's order (Linux; elsewhere empty)."""
    if not sys.platform.startswith("linux"):
        return []
    import fcntl

    found: list[LanAddress] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        for _, name in socket.if_nameindex():
            request = struct.pack("256s", name.encode()[:15])
            try:
                answer = fcntl.ioctl(probe.fileno(), _SIOCGIFADDR, request)
            except OSError:  # no IPv4 on this interface (EADDRNOTAVAIL), or it went away
                continue
            ip = socket.inet_ntoa(answer[20:24])
            if _usable(ip):
                found.append(LanAddress(ip, name))
    return found


def hostname_ipv4s() -> list[str]:
    """What this machine's own name resolves to (often only ``127.0.1.1`` on Debian: then nothing)."""
    with contextlib.suppress(OSError, UnicodeError):
        infos = socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET, socket.SOCK_STREAM)
        return [str(info[4][0]) for info in infos if _usable(str(info[4][0]))]
    return []


def lan_ipv4_addresses() -> list[LanAddress]:
    """This machine's non-loopback IPv4 addresses, each once: the default route's first, link-local
    last."""
    by_ip: dict[str, LanAddress] = {}
    interfaces = interface_ipv4s()
    route = default_route_ipv4()
    if route is not None:
        name = next((a.interface for a in interfaces if a.ip == route), "default route")
        by_ip[route] = LanAddress(route, name)
    for address in interfaces:
        by_ip.setdefault(address.ip, address)
    for ip in hostname_ipv4s():
        by_ip.setdefault(ip, LanAddress(ip, "hostname"))
    found = list(by_ip.values())
    return sorted(found, key=lambda a: ipaddress.IPv4Address(a.ip).is_link_local)  # stable: order kept


@dataclass(frozen=True)
class ServedAddress:
    """One way to reach the server: the UI's and the teleop page's URL on one host."""

    host: str
    where: str
    """What the host is: an interface name, ``"hostname"``, ``"loopback"`` or ``"as bound"``."""
    ui: str
    teleop: str


def _url(host: str, port: int, path: str, token: str | None) -> str:
    shown = f"[{host}]" if ":" in host else host  # an IPv6 literal in a URL is bracketed
    query = f"?token={token}" if token else ""
    return f"http://{shown}:{port}{path}{query}"


def served_addresses(
    host: str,
    port: int,
    token: str | None,
    *,
    teleop_path: str = "/teleop.html",
    lan: list[LanAddress] | None = None,
) -> list[ServedAddress]:
    """Every address a browser can open the server bound to ``host:port`` at, the best first.

    Bound to loopback: ``127.0.0.1`` only (as before). Bound to every interface: each LAN IPv4, then
    the machine's hostname (useful where the network resolves it, e.g. ``name.local`` over mDNS),
    or ``127.0.0.1`` when the machine has no LAN address at all. Bound to one address or name: that.
    ``lan`` replaces the discovery (tests)."""

    def served(shown: str, where: str) -> ServedAddress:
        return ServedAddress(
            shown, where, _url(shown, port, "/", token), _url(shown, port, teleop_path, token)
        )

    if is_loopback(host):
        return [served("127.0.0.1" if host in ("localhost", "127.0.0.1") else host, "loopback")]
    if host not in ANY_HOSTS:
        return [served(host, "as bound")]
    addresses = [served(a.ip, a.interface) for a in (lan if lan is not None else lan_ipv4_addresses())]
    name = socket.gethostname()
    if addresses and name and name != "localhost":
        addresses.append(served(name, "hostname"))
    return addresses or [served("127.0.0.1", "loopback")]


def address_lines(addresses: list[ServedAddress]) -> list[str]:
    """What ``followme demo|run`` prints: every UI address, then every teleop page address, one a line.

    Bound to loopback it is the two lines it always was (``followme UI: http://127.0.0.1:8080/``);
    otherwise each line ends with where its host comes from (``(wlan0)``), after the URL, so that a
    double-click in the terminal selects the URL alone."""

    def where(address: ServedAddress) -> str:
        return "" if address.where == "loopback" else f"  ({address.where})"

    return [f"followme UI: {a.ui}{where(a)}" for a in addresses] + [
        f"teleop page (phone): {a.teleop}{where(a)}" for a in addresses
    ]


__all__ = [
    "ANY_HOSTS",
    "LanAddress",
    "ServedAddress",
    "address_lines",
    "default_route_ipv4",
    "hostname_ipv4s",
    "interface_ipv4s",
    "is_loopback",
    "lan_ipv4_addresses",
    "served_addresses",
]
