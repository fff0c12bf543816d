"""One owner per robot: a lease per plant target, taken before a control process starts.

A **target** is what a control process drives:

- a hardware robot: ``udp:<address>:<port>``, the host normalised — resolved to its
  IP address (``localhost`` and ``127.0.0.1`` are one robot; a name and its address
  are one robot), IPv6 in brackets;
- a simulated arm: ``sim:session-<id>``; each session has its own simulated arm, and
  the lease still makes "one control process per session" hold for it.

A second session asking for a leased target is refused (:class:`LeaseHeld`, the API's
409) naming the session that holds it; the holder is untouched. The lease is released
when the holder's control process has ended (a braked, stopped session still talks to
the robot: it keeps its lease until its process exits).
"""

from __future__ import annotations

import ipaddress
import socket
import threading
from typing import Any

__all__ = ["LeaseHeld", "Leases", "normalise_target"]


class LeaseHeld(Exception):
    def __init__(self, target: str, holder: int) -> None:
        super().__init__(f"{target} is in use by session {holder}")
        self.target, self.holder = target, holder


def _host(host: str) -> str:
    h = host.strip().lower().rstrip(".")
    try:
        ip = ipaddress.ip_address(h.strip("[]"))
    except ValueError:
        try:
            infos = socket.getaddrinfo(h, None, type=socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError):
            return h  # unresolvable: the name itself (starting will fail, saying why)
        ip = ipaddress.ip_address(str(infos[0][4][0]))
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return f"[{ip}]" if ip.version == 6 else str(ip)


def normalise_target(session_id: int, plant: dict[str, Any]) -> str:
    """The lease key of a session's plant (see the module docstring)."""
    if plant.get("kind", "sim") == "hardware":
        return f"udp:{_host(str(plant['host']))}:{int(plant['port'])}"
    return f"sim:session-{session_id}"


class Leases:
    """Thread-safe target → session table."""

    def __init__(self) -> None:
        self._held: dict[str, int] = {}
        self._lock = threading.Lock()

    def take(self, target: str, session_id: int) -> None:
        """Take ``target`` for ``session_id`` (idempotent for the same session)."""
        with self._lock:
            holder = self._held.get(target)
            if holder is not None and holder != session_id:
                raise LeaseHeld(target, holder)
            self._held[target] = session_id

    def release(self, target: str, session_id: int) -> None:
        """Release ``target`` if ``session_id`` holds it (a no-op otherwise)."""
        with self._lock:
            if self._held.get(target) == session_id:
                del self._held[target]

    def holder(self, target: str) -> int | None:
        with self._lock:
            return self._held.get(target)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._held)
