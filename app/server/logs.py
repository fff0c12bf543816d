"""Structured JSON logs with a request id on every line, and the request-id middleware.

- ``RequestIdMiddleware`` (pure ASGI) answers an unhandled exception with a 500 that
  carries the request id, and logs the exception's type and place only. It takes a
  client's ``X-Request-ID`` when it looks like an id (letters, digits, ``-_.``, at
  most 64), or makes one; it is kept in a
  context variable for the request's duration, echoed in the response header, and
  logged with one access line per request: method, route template (``/patients/{id}``,
  never the raw path or query), status and duration. Bodies are never logged.
- ``configure_logging`` (called by ``exorehab serve``, not by ``create_app``, so tests
  keep pytest's logging) installs ``JsonFormatter`` on the root logger.

Patient data stays out of logs: nothing here logs a body, a query string or an
exception's message.

Tokens stay out of logs too. WebSockets carry the bearer token in their query string
(``?token=``, browsers cannot set headers on them), and uvicorn logs every WebSocket
handshake with the raw path and query (``"WebSocket /api/v1/sessions/1/stream?token=…"
[accepted]``, on ``uvicorn.error``, which the access-log switch does not silence).
``RedactTokenFilter``, on the handler ``configure_logging`` installs, rewrites any
``token=…`` in a line to ``token=[redacted]`` (also inside an escaped
``?websocket=…token%3D…`` URL).
"""

from __future__ import annotations

import contextvars
import json
import logging
import re
import time
import traceback
import uuid
from collections.abc import Awaitable, Callable, MutableMapping
from datetime import UTC, datetime
from typing import Any

__all__ = [
    "REQUEST_ID_HEADER",
    "JsonFormatter",
    "RedactTokenFilter",
    "RequestIdFilter",
    "RequestIdMiddleware",
    "configure_logging",
    "current_request_id",
    "redact",
    "route_template",
]

REQUEST_ID_HEADER = "x-request-id"
_ID_OK = re.compile(r"^[A-Za-z0-9._-]{1,64}$")
_request_id: contextvars.ContextVar[str | None] = contextvars.ContextVar("request_id", default=None)
access_log = logging.getLogger("exorehab.access")
server_log = logging.getLogger("exorehab.server")

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


def current_request_id() -> str | None:
    return _request_id.get()


class RequestIdMiddleware:
    """Request ids, the access log line, and (if given) ``observe(method, route, status,
    seconds)`` for each request (the ``/metrics`` latency histogram)."""

    def __init__(self, app: ASGIApp, observe: Any = None) -> None:
        self.app = app
        self.observe = observe

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = dict(scope.get("headers") or []).get(REQUEST_ID_HEADER.encode(), b"")
        text = given.decode("latin-1")
        rid = text if _ID_OK.match(text) else uuid.uuid4().hex
        token = _request_id.set(rid)
        status = 500
        started = False
        start = time.perf_counter()

        async def send_with_id(message: Message) -> None:
            nonlocal status, started
            if message["type"] == "http.response.start":
                status, started = message["status"], True
                headers = list(message.get("headers", []))
                headers.append((REQUEST_ID_HEADER.encode(), rid.encode()))
                message["headers"] = headers
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception as exc:
            frames = traceback.extract_tb(exc.__traceback__)[-6:]
            where = " <- ".join(f"{f.filename}:{f.lineno} {f.name}" for f in reversed(frames))
            # The type and the place, never the message: it may quote patient data.
            server_log.error(
                "unhandled %s at %s", type(exc).__name__, where, extra={"request_id": rid}
            )
            if not started:
                await send_with_id(
                    {
                        "type": "http.response.start",
                        "status": 500,
                        "headers": [(b"content-type", b"application/json")],
                    }
                )
                body = {"detail": "internal error", "request_id": rid}
                await send({"type": "http.response.body", "body": json.dumps(body).encode()})
        finally:
            if self.observe is not None:
                self.observe(
                    scope.get("method", ""),
                    route_template(scope),
                    status,
                    time.perf_counter() - start,
                )
            access_log.info(
                "%s %s %d",
                scope.get("method"),
                route_template(scope),
                status,
                extra={
                    "duration_ms": round(1e3 * (time.perf_counter() - start), 2),
                    "request_id": rid,
                },
            )
            _request_id.reset(token)


def route_template(scope: Scope) -> str:
    """The matched route as a template, ``/api/v1/patients/{patient_id}``: never ids.

    ``scope["route"].path`` is the route's own path, without the prefixes of the
    routers it was included in; those prefixes hold no parameters, so they are the
    leading segments of the request path that the route's own segments do not cover.
    """
    route = getattr(scope.get("route"), "path", None)
    if not isinstance(route, str):
        return "(no route)"
    segments = str(scope.get("path", "")).split("/")
    own = route.count("/")
    prefix = "/".join(segments[: len(segments) - own]) if own else str(scope.get("path", ""))
    return prefix + route


class RequestIdFilter(logging.Filter):
    """Stamps each record with the request id of the request that logged it."""

    def filter(self, record: logging.LogRecord) -> bool:
        if getattr(record, "request_id", None) is None:
            record.request_id = _request_id.get()
        return True


_TOKEN = re.compile(r"(token(?:=|%3D))[^&\s\"'%]+", re.I)
REDACTED = "[redacted]"


def redact(text: str) -> str:
    """``text`` with the value of every ``token=`` (or ``token%3D``) replaced."""
    return _TOKEN.sub(lambda m: m.group(1) + REDACTED, text)


class RedactTokenFilter(logging.Filter):
    """Rewrites a record's message without the values of ``token=`` query parameters."""

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        clean = redact(message)
        if clean != message:
            record.msg, record.args = clean, None
        return True


class JsonFormatter(logging.Formatter):
    """One JSON object per line: t, level, logger, msg, request_id, and extra fields."""

    _STANDARD = set(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {
        "message",
        "color_message",  # uvicorn's copy of msg with terminal colours
    }

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "t": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
            "request_id": getattr(record, "request_id", None),
        }
        out.update({k: v for k, v in vars(record).items() if k not in self._STANDARD})
        if record.exc_info and record.exc_info[0] is not None:
            out["exc_type"] = record.exc_info[0].__name__  # never the message: it may hold data
        return json.dumps(out, default=str)


def configure_logging(level: int = logging.INFO) -> None:
    handler = logging.StreamHandler()
    handler.setFormatter(JsonFormatter())
    handler.addFilter(RequestIdFilter())
    handler.addFilter(RedactTokenFilter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        logging.getLogger(name).handlers[:] = []
        logging.getLogger(name).propagate = True
    logging.getLogger("uvicorn.access").disabled = True  # ours names routes, not raw paths
