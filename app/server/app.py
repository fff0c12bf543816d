"""The FastAPI app factory: ``create_app(settings) -> FastAPI``.

The lifespan, in order:

1. applies the Alembic migrations (``migrate.upgrade``, idempotent at head);
2. opens the engine and the session factory (``app.state.engine``/``.sessionmaker``);
3. starts the control runtime, if one was given (``_start_runtime``, see below);
4. allows the 3D viewer process (``app.state.viewer``, ``app.viewer.remote``: its own
   process, spawned at the first view and respawned if lost, owning every viser server,
   127.0.0.1 only; this process imports no viser), and starts the 3D view's own
   listener (``app.state.viewer_listener``, ``app.viewer.listener``, on
   ``EXOREHAB_VIEWER_PORT``: another origin, so the browser renders the view in another
   process), which serves only the client page at ``/viser/`` and the relays
   ``WS /api/v1/{sessions|exercises}/{id}/viser`` (``app.server.routers.viewer``);

and undoes them in reverse at shutdown. Routers, one per domain, are mounted under
``/api/v1``; ``/healthz`` and ``/readyz`` sit at the root for probes, ``/metrics``
beside them (a scrape or admin token); OpenAPI docs at ``/docs`` (off in production
unless ``EXOREHAB_API_DOCS``). Every answer carries the security headers of
``headers``; failed logins are rate limited by ``app.state.login_limiter``
(``ratelimit``). Overload guards
(``limits``): request bodies over ``max_body_bytes`` are a 413 before parsing and
authentication; live streams are capped per user and in all by ``app.state.streams``,
3D views by the hub; heavy checks run in worker processes (``workers``). Run it with one
worker only: each worker would start its own robot loop (and keep its own login
windows).
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.metadata import PackageNotFoundError, version
from typing import Annotated, Any, Protocol

import anyio.to_thread
from fastapi import APIRouter, Depends, FastAPI, HTTPException, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError
from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware

from ..runtime.manager import RuntimeManager as _RuntimeManager
from . import errors, migrate, openapi, workers
from .db import make_engine, make_sessionmaker
from .headers import SecurityHeadersMiddleware, origin_of
from .i18n import N_, LanguageMiddleware, tr
from .limits import BodyLimitMiddleware, InflightLimit, Slots
from .logs import REQUEST_ID_HEADER, RequestIdMiddleware
from .metrics import CONTENT_TYPE, Metrics, scrape_allowed
from .ratelimit import LoginLimiter, LoginPolicy
from .routers import api_router
from .schemas import Readiness
from .settings import Settings
from .ui import mount_ui

__all__ = ["API_PREFIX", "Runtime", "create_app"]

API_PREFIX = "/api/v1"


class Runtime(Protocol):
    """What the server's lifespan needs from the control runtime (and its viser bridge).

    :class:`app.runtime.manager.RuntimeManager` implements it; with ``runtime=None``
    ``app.state.runtime`` is ``None`` and ``/readyz`` says ``"not configured"``.
    """

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def ready(self) -> bool: ...


def _start_runtime(app: FastAPI) -> None:
    """Start the control runtime (its own process: ``app.runtime.supervisor``) and the
    3D views, after the database. The runtime's events are written to the database by
    ``runtime_sync.RuntimeSync`` (subscribed first, so none is missed); then sessions a
    crash left live are caught up from the runtime's journal and marked ``aborted``.
    The 3D view's listener binds its port first: a port in use fails before anything
    runs."""
    listener = app.state.viewer_listener
    listener.bind()
    runtime: Runtime | None = app.state.runtime
    if runtime is not None:
        from ..runtime.manager import RuntimeManager
        from .runtime_sync import RuntimeSync

        sync = None
        if isinstance(runtime, RuntimeManager):
            sync = app.state.runtime_sync = RuntimeSync(runtime, app.state.sessionmaker)
            runtime.journal_floor = sync.last_seq()
        runtime.start()
        if sync is not None:
            sync.recover()
    app.state.viewer.start()  # the 3D views' process (app.viewer.remote): at first use
    listener.start()  # their origin: viser's page and the relays (app.viewer.listener)


def _stop_runtime(app: FastAPI) -> None:
    """HOOK: stop the runtime first at shutdown (protective stop before the DB closes)."""
    app.state.viewer_listener.stop()  # no more browsers on the views
    app.state.viewer.stop()  # the views only read the runtime: stop them first
    runtime: Runtime | None = app.state.runtime
    if runtime is not None:
        runtime.stop()


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: Settings = app.state.settings
    await anyio.to_thread.run_sync(migrate.upgrade, settings.database_url)
    engine = make_engine(settings.database_url)
    app.state.engine = engine
    app.state.sessionmaker = make_sessionmaker(engine)
    app.state.schema_head = migrate.head()
    workers.start(settings.worker_processes)  # heavy checks off the event loop (workers)
    try:
        _start_runtime(app)
        try:
            yield
        finally:
            _stop_runtime(app)
    finally:
        workers.stop()
        engine.dispose()


_DEFAULT_RUNTIME: Any = object()


def create_app(
    settings: Settings | None = None, *, runtime: Runtime | None = _DEFAULT_RUNTIME
) -> FastAPI:
    """Build the app; nothing touches the database until the lifespan starts.

    ``runtime``: by default the real control runtime
    (:class:`app.runtime.manager.RuntimeManager`); ``None`` runs the server without
    one (sessions then answer 503 to actions, and ``/readyz`` says so).
    """
    settings = settings if settings is not None else Settings()
    if runtime is _DEFAULT_RUNTIME:
        runtime = _RuntimeManager(settings)
    app = FastAPI(
        title="exorehab",
        summary="Robot-assisted upper-limb rehabilitation: patients, exercises, sessions.",
        version=_version(),
        lifespan=_lifespan,
        # off in production unless EXOREHAB_API_DOCS says so (app.openapi() still builds
        # the schema, for the tests)
        docs_url="/docs" if settings.docs_enabled else None,
        redoc_url="/redoc" if settings.docs_enabled else None,
        openapi_url="/openapi.json" if settings.docs_enabled else None,
    )
    app.state.settings = settings
    app.state.runtime = runtime
    app.state.login_limiter = LoginLimiter(LoginPolicy.from_settings(settings))
    app.state.metrics = Metrics(app.state)
    # first, so innermost of the middlewares: a request waits for a place only once its
    # body's size has passed (BodyLimitMiddleware is outside it); a busy answer carries
    # the request id and security headers
    app.add_middleware(
        InflightLimit, limit=settings.max_inflight_requests, wait_s=settings.busy_wait_s
    )
    # still before the routing: a too large body is a 413 before parsing and
    # authentication (none of the middlewares outside it reads a body)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    app.add_middleware(RequestIdMiddleware, observe=app.state.metrics.observe)
    from ..viewer.listener import ViewerListener
    from ..viewer.remote import ViewerProcess
    from .headers import host_header, viewer_origin
    from .routers import viewer

    app.state.streams = Slots(
        N_("live streams"), settings.max_streams_per_user, settings.max_streams
    )
    app.state.viewer = ViewerProcess(
        (lambda: runtime.endpoint) if isinstance(runtime, _RuntimeManager) else None,
        max_views=settings.max_views,
        max_views_per_user=settings.max_views_per_user,
    )
    # the 3D view's own origin: its app shares this app's state; started by the lifespan
    app.state.viewer_app = viewer.create_viewer_app(app)
    listener = app.state.viewer_listener = ViewerListener(
        app.state.viewer_app, settings.host, settings.viewer_port, settings.trusted_proxies
    )
    app.add_middleware(
        SecurityHeadersMiddleware,
        csp=settings.content_security_policy,
        # the page may post STOP to the runtime's own listener (another origin unless
        # the proxy routes /estop/ on this one); its port is known once the runtime runs
        connect_extra=(lambda: _estop_origins(runtime))
        if isinstance(runtime, _RuntimeManager)
        else None,
        # the page frames the 3D view from its own origin (its port is known once bound)
        frame_extra=lambda scope: [
            o
            for o in [viewer_origin(settings.viewer_public_url, listener.port, host_header(scope))]
            if o
        ],
    )
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "PATCH", "DELETE"],
            allow_headers=["Authorization", "Content-Type", REQUEST_ID_HEADER],
            expose_headers=[REQUEST_ID_HEADER],
        )
    # outermost: the client address (and scheme) from the trusted proxies only, for
    # everything inside (sign-in throttling, the access log); `exorehab serve` runs
    # uvicorn without its own proxy headers, so this is the one place that decides
    # the request's language (Accept-Language) for every message made inside
    app.add_middleware(LanguageMiddleware)
    app.add_middleware(ProxyHeadersMiddleware, trusted_hosts=settings.trusted_proxies)
    errors.install(app)
    # the 3D views first: POST /sessions/{id}/view-token is not one of the sessions
    # router's /{id}/{action} routes. The relays stay here for scripts; the browser's
    # iframe (/viser/) and its relays are on the viewer's own origin only.
    app.include_router(viewer.router, prefix=API_PREFIX)  # …/view-token (+ viewer_url)
    app.include_router(viewer.socket_router, prefix=API_PREFIX)  # WS …/viser (scripts)
    app.include_router(api_router, prefix=API_PREFIX)
    app.include_router(_probes)
    mount_ui(app, settings.static_dir)  # the browser UI at /: what no route answers, not /api
    openapi.install(app)  # the document names the answers no route declares
    return app


def _estop_origins(runtime: _RuntimeManager) -> list[str]:
    """The e-stop listener's origin, for the page's CSP (none while its port is unknown)."""
    if not runtime.estop_port and not runtime.settings.estop_public_url:
        return []
    origin = origin_of(runtime.estop_url(0))
    return [origin] if origin else []


_probes = APIRouter(tags=["health"])


@_probes.get("/healthz")
def healthz() -> dict[str, str]:
    """Liveness: the process answers."""
    return {"status": "ok"}


@_probes.get("/readyz", response_model=Readiness, responses={503: {"model": Readiness}})
def readyz(request: Request) -> JSONResponse:
    """Readiness: the database answers and is migrated, and the runtime (if any) is ready."""
    state = request.app.state
    try:
        with state.engine.connect() as conn:
            conn.execute(text("SELECT 1"))
            revision = migrate.current(conn)
        database = "ok"
    except SQLAlchemyError as e:
        database, revision = f"unreachable ({type(e).__name__})", None
    migrated = revision is not None and revision == state.schema_head
    runtime: Runtime | None = state.runtime
    runtime_text = "not configured" if runtime is None else "ready" if runtime.ready() else "down"
    ready = database == "ok" and migrated and runtime_text != "down"
    body = Readiness(
        ready=ready,
        database=database,
        migrations=f"{revision} (head {state.schema_head})",
        runtime=runtime_text,
    )
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)


_scraper = HTTPBearer(
    auto_error=False,
    scheme_name="MetricsToken",
    description="The scrape token (EXOREHAB_METRICS_TOKEN) or an admin's login token.",
)


@_probes.get(
    "/metrics",
    response_class=Response,
    responses={
        200: {"content": {CONTENT_TYPE: {}}, "description": "Prometheus text"},
        401: {"description": "no scrape token or admin token"},
    },
)
def metrics(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_scraper)],
) -> Response:
    """Prometheus metrics: loop lateness and misses, sessions, faults, e-stops, latency
    (``app.server.metrics``: a scrape token or an admin's token)."""
    state = request.app.state
    if credentials is None or not scrape_allowed(
        credentials.credentials, state.settings, state.sessionmaker
    ):
        raise HTTPException(401, tr("not authenticated"), headers={"WWW-Authenticate": "Bearer"})
    return Response(state.metrics.render(), media_type=CONTENT_TYPE)


def _version() -> str:
    try:
        return version("exorehab")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "0+unknown"
