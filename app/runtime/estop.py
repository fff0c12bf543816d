"""The runtime's own e-stop listener: STOP shares nothing with the web process.

An HTTP listener (standard library ``ThreadingHTTPServer``: one thread per request,
no framework) in the runtime supervisor, on ``EXOREHAB_ESTOP_HOST:EXOREHAB_ESTOP_PORT``
(127.0.0.1 and a free port by default; behind the compose proxy ``/estop/*`` is routed
here). ``GET /api/v1/sessions/{id}`` gives the dashboard its URL as ``estop_url``.

- ``POST /estop/{session_id}``: the token either as ``Authorization: Bearer …`` (scripts)
  or as the body ``{"token": "…"}`` sent as ``text/plain`` (a browser's CORS *simple*
  request: no preflight round trip before the stop). Bodies over 8 KiB: 413.
- Who may stop: **any signed-in clinician may stop any session** (stopping is always
  safe; a colleague at the next robot must be able to), a session's **view token**
  stops that session only, anything else is refused (401: no/invalid/expired token;
  403: a view token of another session). Tokens are checked here with the server's
  key (HS256 JWT, ``app.server.security``): signature, expiry, subject — no database is
  asked. So a token revoked since it was made (sign-out, a password or role change,
  the idle timeout: ``app.server.security``'s token version) or a deactivated user's
  keeps the power to *stop* until it expires (``EXOREHAB_TOKEN_MINUTES``): a chosen
  trade-off, stopping is always safe and this listener must not depend on the web
  process or the database. Such a token can start, resume or re-arm nothing: those go
  through the web API, which refuses it.
- The answer: ``{"session", "state", "latched", "live", "who", "received_unix_ms",
  "elapsed_ms"}`` once the control process reports torque off (or at most 1 s). Every
  stop is journalled with who pressed it (``via: "estop-listener"``); the web side
  turns the journal entry into an audit entry.
- Connections (keep-alive, idle timeout, no Nagle): :class:`_Handler`.
- ``OPTIONS`` answers CORS preflights for the allowed origins (the dashboard's own);
  ``GET /estop/healthz`` answers ``{"status": "ok"}``.
"""

from __future__ import annotations

import json
import logging
import re
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import TYPE_CHECKING, Any

import jwt

if TYPE_CHECKING:
    from .supervisor import RuntimeConfig, Supervisor

__all__ = ["MAX_BODY", "EstopListener", "authorise"]

log = logging.getLogger("exorehab.estop")

MAX_BODY = 8192
ALGORITHM = "HS256"  # app.server.security.ALGORITHM (a test keeps them equal)
_PATH = re.compile(r"^/estop/([0-9]{1,12})/?$")


class Refused(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def authorise(token: str, secret: str, session_id: int) -> tuple[int, str]:
    """``(user id, name)`` of a token that may stop ``session_id``; :class:`Refused` if not."""
    if not token:
        raise Refused(401, "sign in to stop a session: no token")
    try:
        claims = jwt.decode(
            token, secret, algorithms=[ALGORITHM], options={"require": ["exp", "iat", "sub"]}
        )
    except jwt.ExpiredSignatureError:
        raise Refused(401, "the token has expired: sign in again") from None
    except jwt.InvalidTokenError:
        raise Refused(401, "invalid token") from None
    sub = claims.get("sub")
    if not (isinstance(sub, str) and sub.isascii() and sub.isdigit() and len(sub) <= 12):
        raise Refused(401, "invalid token")
    scope = claims.get("scope")
    if scope is not None and not (
        scope == "view" and claims.get("target") == f"sessions/{session_id}"
    ):
        raise Refused(403, "this token may not stop that session")
    name = claims.get("name")
    return int(sub), name if isinstance(name, str) and name else f"user {sub}"


class _Handler(BaseHTTPRequestHandler):
    # The connection: HTTP/1.1 keep-alive (the dashboard opens it before the first
    # press and uses it every 20 s, static/js/estop.js warm(): no press waits for a
    # handshake); an idle one is closed after ``timeout`` seconds (a thread each);
    # TCP_NODELAY, so the answer's body (a second write after the headers) is not held
    # back by Nagle's algorithm waiting for the client's delayed ACK.
    protocol_version = "HTTP/1.1"
    timeout = 60
    disable_nagle_algorithm = True
    supervisor: Supervisor
    config: RuntimeConfig

    def log_message(self, format: str, *args: Any) -> None:  # no tokens in any log
        pass

    def send_response(self, code: int, message: str | None = None) -> None:
        """The stdlib's, without its ``Server`` header: no banner (issue 11)."""
        self.log_request(code)
        self.send_response_only(code, message)
        self.send_header("Date", self.date_time_string())

    def _cors(self) -> None:
        origin = self.headers.get("Origin")
        if origin and origin in self.config.allowed_origins:
            self.send_header("Access-Control-Allow-Origin", origin)
            self.send_header("Vary", "Origin")

    def _answer(self, status: int, body: dict[str, Any]) -> None:
        data = json.dumps(body).encode()
        self.send_response(status)
        self._cors()
        self.send_header("Content-Type", "application/json")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def do_OPTIONS(self) -> None:
        self.send_response(204)
        self._cors()
        self.send_header("Access-Control-Allow-Methods", "POST")
        self.send_header("Access-Control-Allow-Headers", "Authorization, Content-Type")
        self.send_header("Access-Control-Max-Age", "600")
        self.send_header("Content-Length", "0")
        self.end_headers()

    def do_GET(self) -> None:
        if self.path.rstrip("/") == "/estop/healthz":
            self._answer(200, {"status": "ok"})
        else:
            self._answer(404, {"detail": "not found"})

    def do_POST(self) -> None:
        received = time.time()
        t0 = time.perf_counter()
        m = _PATH.match(self.path.split("?", 1)[0])
        if m is None:
            self._answer(404, {"detail": "POST /estop/{session_id}"})
            return
        sid = int(m.group(1))
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = -1
        if length < 0 or length > MAX_BODY:
            self.close_connection = True
            self._answer(413, {"detail": f"an e-stop request carries at most {MAX_BODY} bytes"})
            return
        raw = self.rfile.read(length) if length else b""
        auth = self.headers.get("Authorization") or ""
        token = auth[7:].strip() if auth[:7].lower() == "bearer " else ""
        if not token and raw:
            try:
                body = json.loads(raw)
                token = str(body.get("token") or "") if isinstance(body, dict) else ""
            except ValueError:
                token = ""
        try:
            user_id, name = authorise(token, self.config.secret, sid)
        except Refused as exc:
            self._answer(exc.status, {"detail": str(exc)})
            return
        out = self.supervisor.command(sid, "estop", who=name, user_id=user_id, via="estop-listener")
        log.info("e-stop of session %d by user %d (%s)", sid, user_id, out.get("state"))
        self._answer(
            200,
            {
                "session": sid,
                **out,
                "who": name,
                "received_unix_ms": round(received * 1e3, 3),
                "elapsed_ms": round((time.perf_counter() - t0) * 1e3, 3),
            },
        )


class EstopListener(ThreadingHTTPServer):
    daemon_threads = True
    request_queue_size = 64

    def __init__(self, supervisor: Supervisor, config: RuntimeConfig) -> None:
        handler = type("Handler", (_Handler,), {"supervisor": supervisor, "config": config})
        super().__init__((config.estop_host, config.estop_port), handler)

    @property
    def port(self) -> int:
        return int(self.server_address[1])
