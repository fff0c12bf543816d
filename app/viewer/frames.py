"""The runtime's frames, read by the viewer process straight from the runtime supervisor.

:class:`RuntimeFrames` is an ``observer`` client of the runtime (``app.runtime.protocol``:
the hello's ``role`` is ``"observer"``): the runtime pushes it the same ``status``,
``frames`` and ``ended`` events it pushes the web process, and it never watches an
observer's silence, so this process stalling, leaving or dying stops no session
(``tests/viewer/test_process.py`` kills it under a running session). The frames never
pass through the web process.

It offers what :class:`app.viewer.hub.SessionView` reads (the interface of
``RuntimeManager``'s ``get`` and ``frames_since``): per session the decimated 100 Hz rows
(``app.runtime.telemetry.frame_columns(7)``; 6 s kept) and whether a control process is
alive. On connecting it asks for ``sessions`` once, so a session that ended before this
process started is known as ended (its view ends instead of waiting).

The runtime's address and key come with every request for a session view (the web side
knows them; a respawned runtime has new ones): :meth:`RuntimeFrames.use` reconnects when
they change. When the connection is lost every session counts as ended (a runtime that
died took its control processes with it).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
from collections import deque
from typing import Any

from ..runtime.protocol import VERSION, LineReader, ProtocolError, connect, encode

__all__ = ["RuntimeFrames", "Seen"]

log = logging.getLogger("exorehab.viewer")

KEEP = 600  # frames per session (6 s at 100 Hz), as the web side keeps
SESSIONS_RE = 1  # the id of the one request this client makes


class Seen:
    """One session as the runtime's events show it."""

    def __init__(self) -> None:
        self.alive = True
        self.frames: deque[tuple[int, list[float]]] = deque(maxlen=KEEP)


class RuntimeFrames:
    """An observer of the runtime (see the module docstring)."""

    def __init__(self, timeout: float = 10.0) -> None:
        self.timeout = timeout
        self.endpoint: tuple[str, str] | None = None
        self.sessions: dict[int, Seen] = {}
        self._sock: socket.socket | None = None
        self._connected = threading.Event()
        self._lock = threading.Lock()

    def use(self, address: str, key: str) -> None:
        """Be connected to the runtime at ``address`` (``unix:/path``), presenting ``key``;
        reconnects if that is not the runtime it reads now, or if the connection was lost.
        ``OSError``/``ProtocolError`` if it cannot."""
        with self._lock:
            if self.endpoint == (address, key) and self._connected.is_set():
                return
            self.close()
            sock = connect(address, self.timeout)
            sock.settimeout(self.timeout)
            sock.sendall(encode({"op": "hello", "v": VERSION, "key": key, "role": "observer"}))
            reader = LineReader(sock)
            hello = reader.read()
            if not hello or not hello.get("ok"):
                sock.close()
                raise ProtocolError("the control runtime refused the viewer's connection")
            sock.settimeout(None)
            sock.sendall(encode({"op": "sessions", "id": SESSIONS_RE}))
            self._sock, self.endpoint = sock, (address, key)
            self._connected.set()
            threading.Thread(
                target=self._read, args=(reader, sock), name="viewer-runtime", daemon=True
            ).start()

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                sock.close()

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def _seen(self, session_id: int) -> Seen:
        seen = self.sessions.get(session_id)
        if seen is None:
            seen = self.sessions[session_id] = Seen()
        return seen

    def _read(self, reader: LineReader, sock: socket.socket) -> None:
        try:
            while (msg := reader.read()) is not None:
                self.on_message(msg)
        except (OSError, ProtocolError, ValueError) as exc:
            log.warning("viewer: the runtime connection ended (%s)", type(exc).__name__)
        if self._sock is sock or self._sock is None:
            self._connected.clear()
            for seen in list(self.sessions.values()):
                seen.alive = False  # the runtime is gone (or this reader): nothing more comes

    def on_message(self, msg: dict[str, Any]) -> None:
        """One line from the runtime: an event, or the answer to ``sessions``."""
        if msg.get("re") == SESSIONS_RE:
            for sid, status in (msg.get("sessions") or {}).items():
                seen = self.sessions.get(int(sid))
                if seen is None:  # an event may have come first: it is newer
                    self._seen(int(sid)).alive = bool(status.get("live"))
            return
        ev, sid = msg.get("ev"), msg.get("session")
        if not isinstance(sid, int):
            return
        if ev == "status":
            self._seen(sid).alive = True
        elif ev == "ended":
            self._seen(sid).alive = False
        elif ev == "frames":
            seen = self._seen(sid)
            first = int(msg["first"])
            if seen.frames and first <= seen.frames[-1][0]:
                seen.frames.clear()  # a new control process (re-armed) counts from 0 again
            for i, row in enumerate(msg["rows"]):
                seen.frames.append((first + i, row))

    # -- what the session views read (RuntimeManager's interface) ------------------------
    def get(self, session_id: int) -> Seen | None:
        return self.sessions.get(session_id)

    def frames_since(self, session_id: int, after: int) -> tuple[int, list[list[float]]]:
        """Frames newer than ``after``: ``(last index, rows)``. A view that read frames of
        an earlier control process (indices above the newest) starts over."""
        seen = self.sessions.get(session_id)
        if seen is None:
            return after, []
        frames = list(seen.frames)
        if frames and after > frames[-1][0]:
            after = -1
        rows = [(k, r) for k, r in frames if k > after]
        return (rows[-1][0] if rows else after), [r for _, r in rows]
