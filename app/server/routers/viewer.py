"""The 3D views' routes (issue 10: the viewer's WebSocket relay lives with the routers):
viser's page at ``/viser/`` and WebSocket relays to the viser servers of the viewer
process (``app.viewer.process``, reached through ``app.state.viewer``, an
``app.viewer.remote.ViewerProcess``), behind the dashboard's login. This module imports
no viser: the web process only authorises and relays bytes.

**Where they are served.** The browser reaches the 3D view on an origin of its own, the
viewer listener (``app.viewer.listener``, ``EXOREHAB_VIEWER_PORT``), whose app
:func:`create_viewer_app` serves ``page_router`` (``/viser/``) and ``socket_router``
(the relays) and nothing else, every answer with ``Origin-Agent-Cluster: ?1`` (so the
iframe gets its own renderer process and never stalls STOP: ``static/js/viewer.js``).
The dashboard serves ``router`` (``POST …/view-token``, which also names the viewer's
base URL) and, for scripts and benches (``app.bench_soak``, ``app.bench_runtime``),
``socket_router`` too (same tokens, same checks); it serves no ``/viser/`` page, so no
same-origin (same-process) frame of the view can be made.

**The URL contract** (what ``static/js/viewer.js`` puts in the iframe)::

    <viewer_url>/viser/?websocket=<ws-url, percent-encoded>
    ws-url = ws[s]://<viewer host>/api/v1/sessions/<id>/viser?token=<view token>
           | ws[s]://<viewer host>/api/v1/exercises/<exercise id>/viser?token=<view token>

``viewer_url`` and the view token come from ``POST /api/v1/{sessions|exercises}/<id>/
view-token`` (with the login's bearer; :func:`viewer_url`): the token opens that one
view (and a session's live stream: the patient screen) and nothing else — no REST
call, no other view (``app.server.security.create_view_token``). viser's client shows
its server URL in its panel and prints it to the console, so the login token must not
be in it. (The login token itself is accepted too, for scripts.)

viser's client reads ``?websocket=`` and then rewrites its own URL *unescaped*
(``SearchParamsUtils.ts``: ``?websocket=ws://host/api/v1/sessions/1/viser?token=…``).
That still parses back to the same value on a reload because the nested URL has one
query parameter only and a bearer token is a JWT (base64url and dots: no ``&``, ``#``,
``+`` or ``%``). The URL must be absolute: the client opens the socket in a worker
(a ``blob:`` URL), where a relative URL would not resolve. The token never leaves the
origin (``Referrer-Policy: no-referrer``) and never reaches a log (the access log names
route templates; ``app.server.logs.redact`` scrubs uvicorn's WebSocket lines, the
viewer listener's included). A one-time ticket was considered: viser's client
reconnects on its own with the same URL, which a one-time ticket would break; the view
token is reusable until it expires (as long as a login).

**Authorisation** is the stream's: ``socket_session`` (4401 without a valid token,
4404 for another therapist's session, before any data); an exercise the user may not
see is 4404 too. Then the viewer process makes the view (or joins the one that
exists) and the socket is relayed to its viser server (127.0.0.1), frame for frame
(viser's frames are binary), both ways, with the ``viser-v<version>`` subprotocol the
browser offered passed through and the one the viser server chose answered. A cap on
views closes with 4429, a view that cannot start with 1011, and a view whose process
ended (killed, crashed) with 1011 and ``app.viewer.remote.LOST_REASON`` (the web server
starts a new viewer process at once; viser's client reconnects by itself).

**Why the ``websockets`` library** for the upstream side: it is already installed (it
is viser's own server and uvicorn's WebSocket backend), it is asyncio-native, so the
relay runs in the endpoint's event loop with no thread per connection, and it speaks
subprotocols and binary frames; httpx has no WebSocket client and nothing else
suitable is installed.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
from collections.abc import Callable
from typing import Any

import jwt
import websockets
from fastapi import APIRouter, FastAPI, HTTPException, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from pydantic import BaseModel
from starlette.websockets import WebSocketDisconnect, WebSocketState
from websockets.asyncio.client import ClientConnection, connect
from websockets.typing import Subprotocol

from ...viewer.client import client_html, script_hashes
from ...viewer.common import SessionSetup, ViewerBusy, ViewerError
from ...viewer.remote import LOST_REASON, Handle, ViewerProcess
from .. import exercises as ex
from ..headers import ViewerHeadersMiddleware, dashboard_origins, host_header, viewer_origin
from ..i18n import tr
from ..limits import TOO_MANY
from ..logs import RequestIdMiddleware
from ..models import User
from ..security import (
    CurrentUser,
    SettingsDep,
    create_view_token,
    decode_token,
    guard_socket,
    token_user,
)
from ..settings import Settings
from .exercises import VisibleExercise
from .sessions import OwnedSession, refuse_socket, socket_session

__all__ = [
    "create_viewer_app",
    "page_router",
    "relay",
    "router",
    "socket_router",
    "viewer_url",
]

log = logging.getLogger("exorehab.viewer")

MAX_FRAME = 50 * 1024 * 1024  # viser's own limit (a mesh or a render can be large)
OPEN_TIMEOUT_S = 10.0

page_router = APIRouter(tags=["viewer"])  # GET /viser/: the viewer's origin only
socket_router = APIRouter(tags=["viewer"])  # WS …/viser: the viewer's origin (and scripts)
router = APIRouter(tags=["viewer"])  # POST …/view-token: the dashboard's REST API


@page_router.get("/viser/", response_class=HTMLResponse, include_in_schema=False)
def viser_page() -> Response:
    """viser's client page, as installed (its CSP: ``headers.ViewerHeadersMiddleware``)."""
    return HTMLResponse(client_html(), headers={"Cache-Control": "no-cache"})


@page_router.get("/viser", include_in_schema=False)
def viser_page_slash() -> Response:
    return RedirectResponse("/viser/", status_code=308)


def _hub(websocket: WebSocket | Request) -> ViewerProcess | None:
    hub = getattr(websocket.app.state, "viewer", None)
    return hub if isinstance(hub, ViewerProcess) else None


async def relay(
    websocket: WebSocket, port: int, why_ended: Callable[[], str | None] | None = None
) -> None:
    """Relay ``websocket`` (not yet accepted) to the viser server on 127.0.0.1:``port``
    until either side closes. ``why_ended()`` (blocking: run in a thread), asked when
    the browser is still there: a reason to close with 1011 (the view's process
    ended), or ``None`` (1000, the view ended)."""
    offered = list(websocket.scope.get("subprotocols") or [])
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[Subprotocol(p) for p in offered] or None,
            max_size=MAX_FRAME,
            compression=None,
            open_timeout=OPEN_TIMEOUT_S,
            ping_interval=None,  # the browser's side keeps the connection alive
        )
    except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as exc:
        log.error("3D view relay: cannot reach the view (%s)", type(exc).__name__)
        await refuse_socket(websocket, 1011, "the 3D view is not available")
        return
    async with upstream:
        await websocket.accept(subprotocol=upstream.subprotocol)
        down = asyncio.create_task(_to_browser(upstream, websocket))
        up = asyncio.create_task(_to_viser(websocket, upstream))
        try:
            await asyncio.wait({down, up}, return_when=asyncio.FIRST_COMPLETED)
        finally:  # also when the relay itself is cancelled (a revoked token: guard_socket)
            for task in (down, up):
                task.cancel()
            for task in (down, up):
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task
    if websocket.client_state == WebSocketState.CONNECTED:
        why = await run_in_threadpool(why_ended) if why_ended is not None else None
        code, reason = (1000, "the 3D view ended") if why is None else (1011, why)
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close(code=code, reason=reason)


async def _to_browser(upstream: ClientConnection, websocket: WebSocket) -> None:
    with contextlib.suppress(websockets.exceptions.ConnectionClosed, WebSocketDisconnect):
        async for message in upstream:
            if isinstance(message, bytes):
                await websocket.send_bytes(message)
            else:
                await websocket.send_text(message)


async def _to_viser(websocket: WebSocket, upstream: ClientConnection) -> None:
    with contextlib.suppress(websockets.exceptions.ConnectionClosed, WebSocketDisconnect):
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            if message.get("bytes") is not None:
                await upstream.send(message["bytes"])
            elif message.get("text") is not None:
                await upstream.send(message["text"])


async def _open(websocket: WebSocket, make: Any, *args: Any) -> Handle | None:
    try:
        view: Handle = await run_in_threadpool(make, *args)
    except ViewerBusy as exc:  # a cap on views (app.viewer.hub): a reason in words
        await refuse_socket(websocket, TOO_MANY, str(exc)[:120])
        return None
    except ViewerError as exc:
        await refuse_socket(websocket, 1011, str(exc)[:120])
        return None
    return view


async def _watch(websocket: WebSocket, hub: ViewerProcess, view: Handle) -> None:
    """Relay ``websocket`` to ``view``; its user holds the view until the relay ends."""
    try:
        await relay(websocket, view.port, lambda: LOST_REASON if hub.lost(view, True) else None)
    finally:
        await run_in_threadpool(hub.release, view)


def _subject(websocket: WebSocket, token: str) -> str | None:
    """The user id of a ``token`` that was just accepted (the key of the caps)."""
    try:
        sub = decode_token(token, websocket.app.state.settings).get("sub")
    except jwt.InvalidTokenError:
        return None
    return sub if isinstance(sub, str) else None


@socket_router.websocket("/sessions/{session_id}/viser")
async def session_viser(websocket: WebSocket, session_id: int, token: str = "") -> None:
    """The live session's 3D view (arm, ghost at the reference, handle trail, limits)."""
    found = await socket_session(websocket, session_id, token, view=True)
    if found is None:
        return
    row, patient = found
    hub = _hub(websocket)
    if hub is None:
        await refuse_socket(websocket, 1011, "the 3D view is not configured on this server")
        return
    setup = SessionSetup(
        patient=dataclasses.asdict(ex.patient_profile(patient)) if patient is not None else {},
        rom_lower_deg=tuple(patient.rom_lower_deg) if patient is not None else None,
        rom_upper_deg=tuple(patient.rom_upper_deg) if patient is not None else None,
        q0=tuple((row.loop_health or {}).get("q") or ()) or None,
    )
    user = _subject(websocket, token)
    view = await _open(websocket, hub.session_view, row.id, setup, user)
    if view is not None:  # closed with 4401 within 5 s of the token's revocation
        work = _watch(websocket, hub, view)
        await guard_socket(websocket, token, f"sessions/{row.id}", work)


def _exercise_preview(app: Any, exercise_id: str, token: str) -> tuple[int, Any]:
    with app.state.sessionmaker() as db:
        view_of = f"exercises/{exercise_id}"
        user = token_user(token, app.state.settings, db, view_of=view_of, app=app)
        if user is None:
            return 4401, None
        entry = ex.find(db, user, exercise_id) if len(exercise_id) <= 64 else None
        if entry is None:
            return 4404, None
        return 0, ex.detail(entry).preview


class ViewToken(BaseModel):
    token: str  # opens only this 3D view (app.server.security.create_view_token)
    expires_in_s: int
    # the 3D view's base URL (its own origin): the iframe is <viewer_url>/viser/?websocket=…
    viewer_url: str


def viewer_url(request: Request) -> str:
    """The viewer listener's base URL for the browser that sent ``request`` to the
    dashboard: ``EXOREHAB_VIEWER_PUBLIC_URL`` (a proxy), else
    ``http://<the host name it used>:<the listener's port>``; 503 while none runs."""
    settings: Settings = request.app.state.settings
    if settings.viewer_public_url:
        return settings.viewer_public_url
    listener = getattr(request.app.state, "viewer_listener", None)
    port = listener.port if listener is not None and listener.running else 0
    origin = viewer_origin("", port, host_header(request.scope))
    if origin is None:
        raise HTTPException(503, tr("the 3D view's listener is not running"))
    return origin


def _view_token(
    user: User,
    settings: Settings,
    target: str,
    request: Request,
    hub: ViewerProcess | None = None,
) -> ViewToken:
    """429 when a cap on views would refuse this one now (``ViewerProcess.refusal``)."""
    why = hub.refusal(target.replace("s/", "-", 1), str(user.id)) if hub is not None else None
    if why is not None:
        raise HTTPException(429, why)
    return ViewToken(
        token=create_view_token(user, settings, target),
        expires_in_s=60 * settings.token_minutes,
        viewer_url=viewer_url(request),
    )


@router.post("/sessions/{session_id}/view-token", response_model=ViewToken)
def session_view_token(
    row: OwnedSession, user: CurrentUser, settings: SettingsDep, request: Request
) -> ViewToken:
    """A token for this session's 3D view only: the iframe's URL carries it, not the
    login token (viser's client shows and logs its URL); and the 3D view's base URL
    (``viewer_url``, its own origin). 429 if a cap on views refuses one more for this
    user now; 503 if the 3D view's listener is not running."""
    return _view_token(user, settings, f"sessions/{row.id}", request, _hub(request))


@router.post("/exercises/{exercise_id}/view-token", response_model=ViewToken)
def exercise_view_token(
    entry: VisibleExercise, user: CurrentUser, settings: SettingsDep, request: Request
) -> ViewToken:
    """A token for this exercise's 3D preview only (429 as for the sessions)."""
    return _view_token(user, settings, f"exercises/{entry.id}", request, _hub(request))


@socket_router.websocket("/exercises/{exercise_id}/viser")
async def exercise_viser(websocket: WebSocket, exercise_id: str, token: str = "") -> None:
    """An exercise's reference, looped in 3D; 4401 / 4404 as for the sessions."""
    code, preview = await run_in_threadpool(_exercise_preview, websocket.app, exercise_id, token)
    if preview is None:
        reason = "login required" if code == 4401 else "exercise not found"
        await refuse_socket(websocket, code, reason)
        return
    hub = _hub(websocket)
    if hub is None:
        await refuse_socket(websocket, 1011, "the 3D view is not configured on this server")
        return
    user = _subject(websocket, token)
    view = await _open(websocket, hub.exercise_view, exercise_id, preview.t, preview.q, user)
    if view is not None:
        work = _watch(websocket, hub, view)
        await guard_socket(websocket, token, f"exercises/{exercise_id}", work)


def _ancestors(state: Any) -> Any:
    settings: Settings = state.settings

    def ancestors(scope: Any) -> list[str]:
        return dashboard_origins(
            str(scope.get("scheme", "http")),
            host_header(scope),
            settings.port,
            settings.cors_origins,
        )

    return ancestors


def create_viewer_app(dashboard: FastAPI) -> FastAPI:
    """The app of the 3D view's own origin (``app.viewer.listener``): ``/viser/`` and the
    relays only (no REST API, no docs, no UI: anything else is a 404), sharing the
    dashboard's ``state`` (settings, database, runtime, hub: its lifespan owns them).
    Every answer carries ``Origin-Agent-Cluster: ?1`` and the view's CSP, framed by the
    dashboard's origin(s) only (``app.server.headers.ViewerHeadersMiddleware``)."""
    app = FastAPI(title="exorehab 3D view", docs_url=None, redoc_url=None, openapi_url=None)
    app.state = dashboard.state
    app.add_middleware(RequestIdMiddleware)
    app.add_middleware(
        ViewerHeadersMiddleware, script_hashes=script_hashes, ancestors=_ancestors(app.state)
    )
    app.include_router(page_router)
    app.include_router(socket_router, prefix="/api/v1")
    return app
