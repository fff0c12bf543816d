"""Overload guards: the request body limit and the caps on live streams and 3D views.

**Body limit** (:class:`BodyLimitMiddleware`, a pure ASGI middleware): a request body
larger than ``EXOREHAB_MAX_BODY_BYTES`` (default 1 MiB), or than its endpoint's own
limit (:data:`ROUTE_BODY_LIMITS`: only the CSV upload needs more), is answered
``413 {"detail": "..."}`` *before* anything parses it and before authentication (the
middleware sits outside the routing, where the dependencies that check the token run):

- a ``Content-Length`` over the limit is refused at once, without reading a byte;
- a body of unknown length (chunked) is counted as the application reads it: the chunk
  that passes the limit is never handed on, the application's ``receive`` raises
  :class:`BodyTooLarge` (an ``HTTPException``, so FastAPI's body reader passes it on
  instead of turning it into a 400), and whatever the application answers then is
  replaced by the 413. So nothing behind it ever holds more than the limit.

It is installed inside the request-id, security-header and CORS middlewares (none of
them reads a body), so a 413 carries the same headers, request id and access-log line
as every other answer; WebSocket and lifespan scopes pass through.

**Requests in flight** (:class:`InflightLimit`, a pure ASGI middleware): at most
``EXOREHAB_MAX_INFLIGHT_REQUESTS`` API requests (``/api/…``) are inside the application
at once; more wait for a place (asynchronously, holding nothing) up to
``EXOREHAB_BUSY_WAIT_S``, then get ``503 {"detail": "the server is busy …"}`` with
``Retry-After``. Why: FastAPI runs each sync dependency and the endpoint in separate
hops to its thread pool (40 threads); a request checks its database connection out in
the first hop (the login check) and keeps it through the others. With more requests in
flight than the pool has connections, every thread can be waiting for a connection
that a request waiting for a thread holds: a circular wait that only the pool's 30 s
timeout breaks (measured: the soak bench's 50 REST/s flood jammed the dashboard for
five minutes, 500s with ``TimeoutError`` and re-arms that failed). With fewer requests
in flight than connections (``app.server.db``: 45), a request always gets its
connection. A session's action (``POST /api/v1/sessions/{id}/{action}``: start, pause,
resume, stop, e-stop, re-arm) never waits: it passes the limit, so a flood of reads
cannot hold a therapist's STOP or Pause (measured: the soak bench's final stops were
answered 503 busy behind its 50 REST/s); they are few, and the pool keeps 13
connections beyond the limit for them and the runtime's journal.

**Caps** (:class:`Slots`): a per-user and a global count of something held open (a
live stream, a 3D view). ``take(user)`` answers ``None`` (taken; ``give_back`` later)
or the refusal in words, which the WebSocket endpoints send with close code
:data:`TOO_MANY` (4429, after HTTP 429) and REST endpoints as a 429.

Imports nothing from the project.
"""

from __future__ import annotations

import asyncio
import json
import math
import re
import threading
from collections.abc import Awaitable, Callable, Mapping, MutableMapping
from typing import Any

from starlette.exceptions import HTTPException

from .i18n import fmt, tr

__all__ = [
    "DEFAULT_MAX_BODY_BYTES",
    "ROUTE_BODY_LIMITS",
    "TOO_MANY",
    "BodyLimitMiddleware",
    "BodyTooLarge",
    "InflightLimit",
    "Slots",
]

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

DEFAULT_MAX_BODY_BYTES = 1 << 20
"""1 MiB: a 2000-waypoint custom exercise in full precision is about 0.4 MB."""
ROUTE_BODY_LIMITS: dict[tuple[str, str], int] = {
    # the CSV upload: a file of up to 1 MiB (routers.exercises) plus the multipart
    # framing and the form fields (name ≤ 128, description ≤ 4000 characters)
    ("POST", "/api/v1/exercises/upload"): (1 << 20) + (64 << 10),
}
"""(method, path) → its own body limit [bytes], where an endpoint needs more."""
TOO_MANY = 4429
"""WebSocket close code of a refused stream or view: 4000 + HTTP's 429."""


class BodyTooLarge(HTTPException):
    """The request body passed its limit (raised from the application's ``receive``)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, _too_large(limit))
        self.limit = limit


def _too_large(limit: int) -> str:
    return tr(
        "the request body is larger than {n} bytes ({size}), the limit here",
        n=limit,
        size=_mib(limit),
    )


def _mib(n: int) -> str:
    return fmt(n / (1 << 20), ".3g") + " MiB" if n >= 1 << 20 else fmt(n / 1024, ".3g") + " KiB"


class BodyLimitMiddleware:
    """413 for a request body over its limit, before it is read (module docstring)."""

    def __init__(
        self,
        app: ASGIApp,
        max_bytes: int = DEFAULT_MAX_BODY_BYTES,
        routes: Mapping[tuple[str, str], int] | None = None,
    ) -> None:
        if max_bytes < 1:
            raise ValueError(f"max_bytes must be ≥ 1, got {max_bytes}")
        self.app = app
        self.max_bytes = max_bytes
        self.routes = dict(ROUTE_BODY_LIMITS if routes is None else routes)

    def limit_of(self, method: str, path: str) -> int:
        return self.routes.get((method, path.rstrip("/") or "/"), self.max_bytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.limit_of(scope.get("method", ""), scope.get("path", ""))
        length = _content_length(scope)
        if length is not None and length > limit:
            await _answer_413(send, limit)  # not a byte of the body read
            return
        seen = 0
        exceeded = False
        replaced = False

        async def counted() -> Message:
            nonlocal seen, exceeded
            if exceeded:
                raise BodyTooLarge(limit)
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    exceeded = True
                    raise BodyTooLarge(limit)  # this chunk goes no further
            return message

        async def guarded(message: Message) -> None:
            nonlocal replaced
            if not exceeded:
                await send(message)
            elif message["type"] == "http.response.start" and not replaced:
                replaced = True
                await _answer_413(send, limit)  # whatever the app made of it, it is a 413

        try:
            await self.app(scope, counted, guarded)
        except BodyTooLarge:
            if not replaced:
                await _answer_413(send, limit)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers") or ():
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None  # the server refuses a malformed length itself
    return None


async def _answer(send: Send, status: int, detail: str, *headers: tuple[bytes, bytes]) -> None:
    """A JSON ``{"detail": …}`` answer straight from the middleware (the app never saw
    the request)."""
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *headers,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


async def _answer_413(send: Send, limit: int) -> None:
    # connection: close: the rest of the body is not read
    await _answer(send, 413, _too_large(limit), (b"connection", b"close"))


ACTION_PATH = re.compile(r"/api/v1/sessions/[0-9]+/(start|pause|resume|stop|estop|rearm)/?")
"""A session's action: it passes :class:`InflightLimit` (never queues behind reads)."""


class InflightLimit:
    """At most ``limit`` API requests inside the app; more wait ``wait_s``, then 503.

    Only ``http`` scopes under ``prefix`` count (health probes, static files and
    WebSockets pass); a session's action (:data:`ACTION_PATH`) passes too.
    """

    def __init__(
        self, app: ASGIApp, limit: int, wait_s: float = 10.0, prefix: str = "/api/"
    ) -> None:
        if limit < 1 or not wait_s > 0:
            raise ValueError(f"limit must be ≥ 1 and wait_s > 0, got {limit}, {wait_s}")
        self.app, self.limit, self.wait_s, self.prefix = app, limit, wait_s, prefix
        self._sem: asyncio.Semaphore | None = None  # made on the server's event loop
        self.inside = 0  # requests inside the application now (for tests and /metrics)
        self.refused = 0  # answered 503 busy since start

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "")
        if (
            scope["type"] != "http"
            or not path.startswith(self.prefix)
            or (scope.get("method") == "POST" and ACTION_PATH.fullmatch(path))
        ):
            await self.app(scope, receive, send)
            return
        if self._sem is None:
            self._sem = asyncio.Semaphore(self.limit)
        try:
            await asyncio.wait_for(self._sem.acquire(), self.wait_s)
        except TimeoutError:
            self.refused += 1
            await _answer_busy(send, self.wait_s)
            return
        self.inside += 1
        try:
            await self.app(scope, receive, send)
        finally:
            self.inside -= 1
            self._sem.release()


async def _answer_busy(send: Send, wait_s: float) -> None:
    detail = tr(
        "the server is busy (no place for this request in {wait} s): try again", wait=fmt(wait_s)
    )
    retry = str(max(1, math.ceil(wait_s / 10))).encode()
    await _answer(send, 503, detail, (b"retry-after", retry))


class Slots:
    """At most ``per_user`` held by one user and ``total`` by everyone (thread-safe).

    ``what`` names the thing in the refusals ("live streams"), an English template
    (``i18n.N_``) the refusal translates.
    """

    def __init__(self, what: str, per_user: int, total: int) -> None:
        if per_user < 1 or total < 1:
            raise ValueError(f"caps must be ≥ 1, got per_user={per_user} total={total}")
        self.what, self.per_user, self.total = what, per_user, total
        self._held: dict[Any, int] = {}
        self._lock = threading.Lock()

    def take(self, user: Any) -> str | None:
        """Take one for ``user``: ``None`` if taken, else why not (a sentence)."""
        with self._lock:
            mine = self._held.get(user, 0)
            if mine >= self.per_user:
                return tr(
                    "too many {what} open for this user (at most {n}): close one and try again",
                    what=tr(self.what),
                    n=self.per_user,
                )
            if sum(self._held.values()) >= self.total:
                return tr(
                    "too many {what} open on this server (at most {n}): try again later",
                    what=tr(self.what),
                    n=self.total,
                )
            self._held[user] = mine + 1
            return None

    def give_back(self, user: Any) -> None:
        with self._lock:
            left = self._held.get(user, 0) - 1
            if left > 0:
                self._held[user] = left
            else:
                self._held.pop(user, None)

    def held(self, user: Any = None) -> int:
        """How many ``user`` holds (``None``: everyone)."""
        with self._lock:
            return sum(self._held.values()) if user is None else self._held.get(user, 0)
