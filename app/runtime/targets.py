"""Where a hardware session may send its link: a checked host and port (issue 11).

A hardware plant's ``host`` is one of

- an **IP literal** (``192.168.1.20``, ``fd00::20``; IPv6 also in brackets), or
- a **DNS name** in the strict hostname grammar of RFC 1123 (:data:`HOSTNAME`: labels of
  ASCII letters, digits and inner hyphens, 1–63 characters each, 253 in all, one
  optional trailing dot). Anything else — spaces, ``;``, ``/``, ``@``, ``%``, quotes,
  non-ASCII — is refused before any lookup.

A name is resolved (``getaddrinfo``, bounded by ``timeout``: a lookup that hangs is a
refusal, not a hung request) and **every** address it resolves to must pass, so a name
cannot smuggle a second, forbidden address. An address passes when

- it is inside one of the allowed networks (``EXOREHAB_HARDWARE_NETWORKS``, default
  :data:`DEFAULT_NETWORKS`: loopback, 10/8, 172.16/12, 192.168/16 and fc00::/7 — a
  robot sits on the clinic's own network or, for the emulator, on this machine), and
- it is none of: unspecified (``0.0.0.0``, ``::``), link-local (169.254/16 — which
  holds the cloud metadata address 169.254.169.254 — and fe80::/10), multicast,
  broadcast (255.255.255.255, and the last address of an allowed IPv4 network) or
  reserved (240/4). These are refused *whatever the setting
  says*, so widening it to ``0.0.0.0/0`` still cannot reach a metadata service.

IPv4-mapped IPv6 (``::ffff:169.254.169.254``) is judged as the IPv4 address it maps.
The port is 1–65535.

The check runs when a session is created (422) and again when it is started or
re-armed (DNS may have changed since): the control process is then given the checked
address, not the name, so what it connects to is what was checked.

Imports nothing from the project.
"""

from __future__ import annotations

import ipaddress
import re
import socket
import threading
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future
from typing import Any

__all__ = [
    "DEFAULT_NETWORKS",
    "HOSTNAME",
    "RESOLVE_TIMEOUT_S",
    "Network",
    "Resolver",
    "TargetRefused",
    "check_target",
    "parse_networks",
    "system_resolver",
]

Network = ipaddress.IPv4Network | ipaddress.IPv6Network
Address = ipaddress.IPv4Address | ipaddress.IPv6Address
Resolver = Callable[[str, float], Sequence[str]]
"""``resolver(name, timeout_s)``: the name's addresses; raises ``OSError`` (or
``TimeoutError``) when it cannot answer within ``timeout_s``."""

DEFAULT_NETWORKS = (
    "127.0.0.0/8",
    "::1/128",
    "10.0.0.0/8",
    "172.16.0.0/12",
    "192.168.0.0/16",
    "fc00::/7",
)
RESOLVE_TIMEOUT_S = 2.0
"""[s] the longest a name's lookup may take (a clinic's DNS answers in milliseconds)."""
HOSTNAME = re.compile(
    r"(?=.{1,253}\.?\Z)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
    r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*\.?\Z"
)
"""RFC 1123 host names, ASCII only."""


class TargetRefused(ValueError):
    """The host or port is not an allowed hardware target; the message says why."""


def parse_networks(values: Iterable[str]) -> tuple[Network, ...]:
    """The allowed networks of the setting (``"10.0.0.0/8"``, ``"fd00::/8"``, ...)."""
    out: list[Network] = []
    for v in values:
        try:
            out.append(ipaddress.ip_network(v.strip(), strict=True))
        except ValueError as e:
            raise ValueError(
                f"not a network (address/prefix, host bits zero): {v!r} ({e})"
            ) from None
    return tuple(out)


def _refusal(ip: Address) -> str | None:
    """Why ``ip`` is never a target, or ``None``."""
    if ip.is_unspecified:
        return "an unspecified address"
    if ip.is_link_local:
        return "link-local (169.254.0.0/16, fe80::/10: cloud metadata lives there)"
    if ip.is_multicast:
        return "multicast"
    if isinstance(ip, ipaddress.IPv4Address) and ip == ipaddress.IPv4Address("255.255.255.255"):
        return "the broadcast address"
    if ip.is_reserved and not ip.is_loopback:  # ::1 lies in the reserved ::/8
        return "a reserved address"
    return None


def _address(text: str) -> Address | None:
    try:
        ip = ipaddress.ip_address(text)
    except ValueError:
        return None
    if isinstance(ip, ipaddress.IPv6Address):
        if ip.scope_id is not None:
            ip = ipaddress.IPv6Address(text.split("%", 1)[0])
        if ip.ipv4_mapped is not None:
            return ip.ipv4_mapped
    return ip


def _check_address(host: str, ip: Address, networks: Sequence[Network]) -> None:
    why = _refusal(ip)
    if why is None and isinstance(ip, ipaddress.IPv4Address):
        # the last address of an allowed IPv4 network is its broadcast
        for net in networks:
            if (
                isinstance(net, ipaddress.IPv4Network)
                and net.prefixlen < 31
                and ip == net.broadcast_address
            ):
                why = f"the broadcast address of {net}"
    if why is not None:
        raise TargetRefused(f"host {host!r}: {ip} is {why}; it cannot be a robot")
    if not any(ip.version == net.version and ip in net for net in networks):
        allowed = ", ".join(str(n) for n in networks) or "none"
        raise TargetRefused(
            f"host {host!r}: {ip} is outside the allowed hardware networks ({allowed}; "
            "setting EXOREHAB_HARDWARE_NETWORKS)"
        )


def check_target(
    host: str,
    port: Any,
    networks: Sequence[Network],
    resolver: Resolver,
    timeout: float = RESOLVE_TIMEOUT_S,
) -> str:
    """The checked address to connect to for ``host:port``; :class:`TargetRefused` if
    any rule of the module docstring fails."""
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise TargetRefused(f"port {port!r}: must be an integer from 1 to 65535")
    text = host.strip()
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
    literal = _address(text)
    if literal is not None:
        _check_address(host, literal, networks)
        return str(literal)
    if not HOSTNAME.match(text) or text.replace(".", "").isdigit():
        raise TargetRefused(
            f"host {host!r}: not an IP address or a host name (letters, digits, '-' and '.' only)"
        )
    try:
        found = list(resolver(text, timeout))
    except (OSError, UnicodeError) as e:
        raise TargetRefused(
            f"host {host!r}: cannot be resolved (no such name, or no answer within "
            f"{timeout:g} s: {type(e).__name__})"
        ) from None
    addresses = [a for a in (_address(str(x)) for x in found) if a is not None]
    if not addresses:
        raise TargetRefused(f"host {host!r}: resolves to no address")
    for ip in addresses:
        _check_address(host, ip, networks)
    return str(addresses[0])


def system_resolver(name: str, timeout: float) -> list[str]:
    """The system's ``getaddrinfo`` for ``name``, waited for at most ``timeout`` [s].

    ``getaddrinfo`` takes no timeout; it runs in a daemon thread, and a lookup still
    running after ``timeout`` raises ``TimeoutError`` (the thread ends when the system's
    own resolver gives up)."""
    done: Future[list[str]] = Future()

    def lookup() -> None:
        try:
            infos = socket.getaddrinfo(name, None, type=socket.SOCK_DGRAM)
            done.set_result(sorted({str(i[4][0]) for i in infos}))
        except BaseException as e:  # handed to the caller
            done.set_exception(e)

    threading.Thread(target=lookup, name="resolve-target", daemon=True).start()
    try:
        return done.result(timeout)
    except TimeoutError:
        raise TimeoutError(f"no answer for {name!r} within {timeout:g} s") from None
