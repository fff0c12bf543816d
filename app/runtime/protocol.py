"""The runtime protocol: how the web process (a client) talks to the runtime supervisor.

Version 1. Transport: a stream socket; today a Unix-domain socket (``unix:/path``) in a
directory only the server's user can open. The protocol itself knows nothing of the
transport: a clinic with one runtime per robot PC could later carry the same messages
over TLS (``address`` is a string with a scheme for that reason; only ``unix:`` is
implemented).

**Framing.** One message per line: a JSON object, UTF-8, ``\\n``-terminated, at most
:data:`MAX_LINE` bytes. Non-finite floats travel as JSON's ``NaN``/``Infinity`` tokens
(Python's ``json`` reads and writes them).

**Handshake.** The client's first line is ``{"op": "hello", "v": 1, "key": K, "role":
"web"}``; ``K`` is the random key the runtime was started with (given to it on stdin,
never on a command line). The runtime answers ``{"re": 0, "ok": true, "v": 1, "pid":
…, "estop_port": …}`` or closes the connection. A ``web`` client is the one whose
silence the runtime watches (:class:`app.runtime.watch.Watchdog`). Any other role is an
``observer`` (the 3D viewer process): it is sent every event, may only read
(``sessions``, ``journal``, ``leases``; anything else answers ``forbidden``), and is
never watched: its silence or leaving stops nothing.

**Requests** carry an ``id`` (int > 0); each gets exactly one answer ``{"re": id, "ok":
true, …}`` or ``{"re": id, "ok": false, "code": C, "error": "words"}`` with ``C`` one of
:data:`CODES`. Operations:

- ``hb``: the web side is alive (every 0.5 s; no answer);
- ``launch {spec, action, from_state, who, user_id}``: start a session's control
  process (``action``: ``start`` | ``rearm``), taking the plant's lease first; answers
  ``{"state"}`` once armed (``start`` then runs it);
- ``command {session, action, who, user_id}``: ``start`` | ``pause`` | ``resume`` |
  ``stop`` | ``estop`` | ``rearm``; answers ``{"state", "latched", "fault"}``;
- ``limits {session, lower_deg, upper_deg}``: a patient's range of motion edited while
  the session's control process lives (7 finite numbers each): only the narrowing
  applies, at once (``app.safety.Safety.tighten``); answers ``{"state", "lower_deg",
  "upper_deg"}``, the limits the safety layer now checks;
- ``assistance {session, level, who, user_id}``: an assistive session's assistance
  level changed while its control process lives (``level`` a finite number in [0, 1];
  ``illegal`` if the session is not assistive or not armed, running or paused; ``ended``
  if it has no live process): applied from the next period, journalled (event
  ``assistance``, with who and the session time); answers ``{"state", "level"}``, the
  level the control process now uses;
- ``sessions``: every session the runtime holds: ``{"sessions": {id: status}}``;
- ``journal {after}``: journal entries with ``seq > after`` (``{"entries": […]}``);
- ``leases``: ``{"leases": {target: session}}``.

**Events** (runtime → client, no ``re``), never blocking the runtime: a client that
does not read is sent fewer ``status``/``frames`` events (dropped, newest kept), and
``journal`` events it missed are fetched again with ``journal {after}``:

- ``{"ev": "status", "session", "status"}``: the control process's status, ~10 Hz
  and at every transition;
- ``{"ev": "frames", "session", "first", "rows"}``: decimated 100 Hz telemetry frames
  (``app.runtime.telemetry.frame_columns``), ``first`` the index of ``rows[0]``;
- ``{"ev": "journal", "entry"}``: an entry appended (:mod:`app.runtime.journal`);
- ``{"ev": "ended", "session"}``: the control process exited.
"""

from __future__ import annotations

import json
import socket
from typing import Any

__all__ = [
    "CODES",
    "MAX_LINE",
    "VERSION",
    "LineReader",
    "ProtocolError",
    "connect",
    "decode",
    "encode",
    "listen",
]

VERSION = 1
MAX_LINE = 1 << 20
CODES = ("bad_request", "illegal", "conflict", "unavailable", "ended", "forbidden")
"""``illegal``: not allowed in the session's state (HTTP 409); ``conflict``: the plant
target is leased by another session (409); ``unavailable``: the control process could
not start or answer (503); ``ended``: the session has no live control process (it
ended, e.g. its braked linger ran out, while the request travelled: a ``rearm`` is then
a ``launch``, a ``limits`` has nothing to narrow); ``bad_request``: malformed (400);
``forbidden`` (403). A client that does not know a code takes it as ``unavailable``."""


class ProtocolError(Exception):
    """A malformed line, an oversized one, or a wrong version."""


def encode(msg: dict[str, Any]) -> bytes:
    return json.dumps(msg, separators=(",", ":")).encode() + b"\n"


def decode(line: bytes) -> dict[str, Any]:
    try:
        msg = json.loads(line)
    except (UnicodeDecodeError, ValueError) as e:
        raise ProtocolError(f"not a JSON line: {e}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("a message is a JSON object")
    return msg


class LineReader:
    """Split a stream socket's bytes into lines, refusing lines over :data:`MAX_LINE`."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._buf = bytearray()

    def read(self) -> dict[str, Any] | None:
        """The next message, or ``None`` at the end of the stream."""
        while True:
            i = self._buf.find(b"\n")
            if i >= 0:
                line = bytes(self._buf[:i])
                del self._buf[: i + 1]
                return decode(line)
            if len(self._buf) > MAX_LINE:
                raise ProtocolError(f"a line longer than {MAX_LINE} bytes")
            chunk = self.sock.recv(65536)
            if not chunk:
                return None
            self._buf += chunk


def _unix_path(address: str) -> str:
    scheme, sep, rest = address.partition(":")
    if scheme != "unix" or not sep or not rest:
        raise ValueError(f"runtime address {address!r}: only unix:/path is supported")
    return rest


def listen(address: str) -> socket.socket:
    """A listening socket at ``address`` (``unix:/path``; the path must not exist)."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.bind(_unix_path(address))
    sock.listen(16)
    return sock


def connect(address: str, timeout: float = 5.0) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout)
    sock.connect(_unix_path(address))
    sock.settimeout(None)
    return sock
