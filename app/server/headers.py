"""Security headers on every HTTP answer (a pure ASGI middleware).

- ``X-Content-Type-Options: nosniff``: a browser never guesses a type (a telemetry CSV
  is never run as a script).
- ``Referrer-Policy: no-referrer``: URLs, which hold record ids, never leak to other
  sites.
- ``X-Frame-Options: DENY`` and CSP ``frame-ancestors 'none'``: no clickjacking. The
  dashboard's origin frames nothing of its own: the 3D view comes from an origin of its
  own (below).
- ``Cross-Origin-Opener-Policy: same-origin``.
- ``Content-Security-Policy``: ``CSP`` for everything the server serves, which suits a
  UI served from the server's own origin: scripts, styles, images and connections
  (REST and WebSockets, ``ws:``/``wss:`` to the same host) from ``'self'`` only;
  inline styles are allowed, inline scripts are not. ``EXOREHAB_CONTENT_SECURITY_POLICY``
  replaces it. The OpenAPI pages (``/docs``, ``/redoc``) get ``DOCS_CSP``: FastAPI's
  pages load Swagger UI / ReDoc from the jsDelivr CDN with an inline bootstrap script.
- **The 3D view on an origin of its own** (issue 10, "STOP waits behind the 3D view"):
  viser's client (``/viser/``) and its WebSocket relays are served by a second listener
  of the dashboard (``EXOREHAB_VIEWER_PORT``, ``app.viewer.listener``), so the iframe
  is cross-origin, and every answer there carries ``Origin-Agent-Cluster: ?1``
  (:class:`ViewerHeadersMiddleware`): Chromium then gives the frame its own agent
  cluster and renderer process even without site isolation, and its rendering never
  holds up the page's main thread (figures in ``static/js/viewer.js``). The dashboard's
  pages allow that origin in ``frame-src`` (``frame_extra``, :func:`viewer_origin`);
  the view's pages get :func:`viser_csp`, narrow and of their own: ``frame-ancestors``
  the dashboard's origin(s) only (:func:`dashboard_origins`; no ``X-Frame-Options``,
  which cannot name another origin and which ``frame-ancestors`` overrides), its inline
  scripts by SHA-256 hash (never ``'unsafe-inline'`` for scripts),
  ``'wasm-unsafe-eval'`` for its zstd decoder, inline styles, ``blob:`` workers, and
  nothing from any other host.
- **STOP on another origin** (issue 10): the dashboard posts STOP to the session's
  ``estop_url``, the control runtime's own listener. When that URL is absolute (its own
  host or port: ``http://127.0.0.1:8001/estop/12``), the page's ``connect-src`` must
  allow that origin: :func:`csp` builds the policy with extra connect origins
  (:func:`origin_of` turns a URL into one), and the middleware's ``connect_extra`` is a
  function asked on every answer (the listener may bind its port after the app is
  made); its origins join ``connect-src`` of every page but ``/docs``.
  A relative ``estop_url`` (``/estop/12`` behind the proxy) needs nothing. An explicit
  ``EXOREHAB_CONTENT_SECURITY_POLICY`` is taken as written.
- No ``Strict-Transport-Security`` here: the server speaks plain HTTP behind the TLS
  proxy, which sets it (``deploy/Caddyfile``).

The server sets no cookies (it uses bearer tokens), so there are no cookie flags to set;
``tests/deploy/test_security.py`` checks that no answer carries ``Set-Cookie``.

Imports nothing from the project.
"""

from __future__ import annotations

import re
from collections.abc import Awaitable, Callable, MutableMapping, Sequence
from typing import Any
from urllib.parse import urlsplit

__all__ = [
    "CSP",
    "DOCS_CSP",
    "DOCS_PATHS",
    "SecurityHeadersMiddleware",
    "ViewerHeadersMiddleware",
    "csp",
    "dashboard_origins",
    "host_of",
    "origin_of",
    "viewer_origin",
    "viser_csp",
]

CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; font-src 'self' data:; connect-src 'self'; "
    "worker-src 'self' blob:; object-src 'none'; base-uri 'self'; form-action 'self'; "
    "frame-ancestors 'none'"
)
DOCS_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
    "style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net https://fonts.googleapis.com; "
    "font-src 'self' data: https://fonts.gstatic.com; "
    "img-src 'self' data: https://fastapi.tiangolo.com https://cdn.redoc.ly; "
    "connect-src 'self'; worker-src 'self' blob:; object-src 'none'; base-uri 'self'; "
    "frame-ancestors 'none'"
)
DOCS_PATHS = ("/docs", "/redoc")
_ORIGIN = re.compile(r"^(https?)://([A-Za-z0-9.-]+|\[[0-9A-Fa-f:.]+\])(?::([0-9]{1,5}))?$")


def origin_of(url: str) -> str | None:
    """The origin (``scheme://host[:port]``, lower-case, default port dropped) of an
    absolute ``http(s)`` URL; ``None`` for a relative URL (same origin: nothing to
    allow). Anything else (another scheme, a CSP-breaking character) is a ``ValueError``."""
    url = url.strip()
    if not url or (url.startswith("/") and not url.startswith("//")):
        return None
    parts = urlsplit(url)
    origin = f"{parts.scheme}://{parts.netloc}".lower()
    m = _ORIGIN.match(origin)
    if m is None or parts.username or parts.password:
        raise ValueError(f"not an http(s) origin: {url!r}")
    scheme, host, port = m.groups()
    if port is None:
        return origin
    if not 0 < int(port) <= 65535:
        raise ValueError(f"bad port in {url!r}")
    default = {"http": 80, "https": 443}[scheme]
    return f"{scheme}://{host}" if int(port) == default else f"{scheme}://{host}:{int(port)}"


def _origins(values: Sequence[str], what: str) -> list[str]:
    out: list[str] = []
    for origin in values:
        if origin_of(origin) != origin:
            raise ValueError(f"{what} takes origins (scheme://host[:port]), got {origin!r}")
        if origin not in out:
            out.append(origin)
    return out


def csp(connect_extra: Sequence[str] = (), frame_extra: Sequence[str] = ()) -> str:
    """``CSP`` with ``connect_extra`` (origins, e.g. ``origin_of(estop_url)``) added to
    ``connect-src``: the page may POST STOP to the runtime's listener there; and with
    ``frame-src`` set to ``frame_extra`` (the 3D view's origin) when given."""
    extra = _origins(connect_extra, "connect_extra")
    frames = _origins(frame_extra, "frame_extra")
    policy = CSP
    if extra:
        policy = policy.replace("connect-src 'self';", f"connect-src 'self' {' '.join(extra)};")
    if frames:
        policy = policy.replace("object-src", f"frame-src {' '.join(frames)}; object-src", 1)
    return policy


_HOST = re.compile(r"^([A-Za-z0-9.-]+|\[[0-9A-Fa-f:.]+\])(?::[0-9]{1,5})?$")


def host_of(host_header: str) -> str | None:
    """The host name of a ``Host`` header (``127.0.0.1:8000`` → ``127.0.0.1``, ``[::1]:80``
    → ``[::1]``), lower-case, or ``None`` when it is no plain ``host[:port]`` (nothing to
    build a URL or a policy on)."""
    m = _HOST.match(host_header.strip())
    return m.group(1).lower() if m else None


def viewer_origin(public_url: str, port: int, host_header: str) -> str | None:
    """The 3D view's origin as the browser reaches it: ``public_url``'s
    (``EXOREHAB_VIEWER_PUBLIC_URL``, a proxy), else ``http://<the host name the browser
    used for the dashboard>:<port>`` (the viewer listener binds the dashboard's address);
    ``None`` while the port is unknown."""
    if public_url:
        return origin_of(public_url)
    host = host_of(host_header)
    if not port or host is None:
        return None
    return f"http://{host}:{port}"


def dashboard_origins(
    scheme: str, host_header: str, port: int, extra: Sequence[str] = ()
) -> list[str]:
    """The origins the dashboard's pages may have, seen from a request to the 3D view
    (``frame-ancestors`` there): the same scheme and host name on the dashboard's own
    ``port`` (direct) or on the scheme's default port (behind the TLS proxy, which
    forwards the scheme), and ``extra`` (``EXOREHAB_CORS_ORIGINS``: a dashboard served
    from elsewhere). Anything that is no origin is left out."""
    host = host_of(host_header)
    candidates = list(extra)
    if host is not None and scheme in ("http", "https"):
        candidates = [f"{scheme}://{host}:{port}", f"{scheme}://{host}", *candidates]
    out: list[str] = []
    for candidate in candidates:
        try:
            origin = origin_of(candidate)
        except ValueError:
            continue
        if origin and origin not in out:
            out.append(origin)
    return out


def viser_csp(script_hashes: Sequence[str], frame_ancestors: Sequence[str] = ()) -> str:
    """The policy of the 3D view's origin (viser's page at ``/viser/``): ``script_hashes``
    are CSP hash sources (``'sha256-…'``) of the page's inline scripts; everything else
    from ``'self'`` only; framed by ``frame_ancestors`` (origins) only, by none if empty."""
    if not script_hashes or not all(
        h.startswith("'sha256-") and h.endswith("'") for h in script_hashes
    ):
        raise ValueError(f"viser_csp needs 'sha256-...' hash sources, got {list(script_hashes)}")
    ancestors = " ".join(_origins(frame_ancestors, "frame_ancestors")) or "'none'"
    return (
        f"default-src 'self'; script-src 'self' {' '.join(script_hashes)} 'wasm-unsafe-eval'; "
        "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
        "font-src 'self' data:; connect-src 'self' data: blob:; worker-src 'self' blob:; "
        "object-src 'none'; base-uri 'none'; form-action 'none'; "
        f"frame-ancestors {ancestors}"
    )


Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

_STATIC: list[tuple[bytes, bytes]] = [
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (b"cross-origin-opener-policy", b"same-origin"),
]
_VIEWER: list[tuple[bytes, bytes]] = [
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"origin-agent-cluster", b"?1"),  # its own agent cluster, hence its own process
]
_CACHED = 64  # policies kept per middleware (one per Host the browsers use: a handful)


def host_header(scope: Scope) -> str:
    """The request's ``Host`` header ('' if none)."""
    for name, value in scope.get("headers") or ():
        if name == b"host":
            return bytes(value).decode("latin-1")
    return ""


def _add_headers(send: Send, fixed: list[tuple[bytes, bytes]], csp: bytes) -> Send:
    async def send_with_headers(message: Message) -> None:
        if message["type"] == "http.response.start":
            headers = list(message.get("headers", []))
            present = {name.lower() for name, _ in headers}
            for name, value in [*fixed, (b"content-security-policy", csp)]:
                if name not in present:  # an endpoint's own choice wins
                    headers.append((name, value))
            message["headers"] = headers
        await send(message)

    return send_with_headers


class SecurityHeadersMiddleware:
    """The dashboard's headers. ``connect_extra()``: origins the pages may connect to
    (the e-stop listener); ``frame_extra(scope)``: origins they may frame (the 3D view's,
    which depends on the host name the browser used: :func:`viewer_origin`)."""

    def __init__(
        self,
        app: ASGIApp,
        csp: str = "",
        connect_extra: Callable[[], Sequence[str]] | None = None,
        frame_extra: Callable[[Scope], Sequence[str]] | None = None,
    ) -> None:
        self.app = app
        self.explicit = bool(csp)  # EXOREHAB_CONTENT_SECURITY_POLICY: taken as written
        self.csp = (csp or CSP).encode()
        self.connect_extra = connect_extra  # e.g. lambda: [origin of the e-stop listener]
        self.frame_extra = frame_extra  # e.g. lambda scope: [origin of the 3D view]
        self._built: dict[tuple[tuple[str, ...], tuple[str, ...]], bytes] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = str(scope.get("path", ""))
        docs = any(path == p or path.startswith(p + "/") for p in DOCS_PATHS)
        csp = DOCS_CSP.encode() if docs else self._page_csp(scope)
        await self.app(scope, receive, _add_headers(send, _STATIC, csp))

    def _page_csp(self, scope: Scope) -> bytes:
        if self.explicit:
            return self.csp
        connect = tuple(o for o in self.connect_extra() if o) if self.connect_extra else ()
        frames = tuple(o for o in self.frame_extra(scope) if o) if self.frame_extra else ()
        if not connect and not frames:
            return self.csp
        key = (connect, frames)
        built = self._built.get(key)
        if built is None:  # built once per value
            if len(self._built) >= _CACHED:
                self._built.clear()
            built = self._built[key] = csp(connect, frames).encode()
        return built


class ViewerHeadersMiddleware:
    """The 3D view's origin (``app.viewer.listener``): on every answer
    ``Origin-Agent-Cluster: ?1``, ``nosniff``, ``no-referrer`` and :func:`viser_csp` of
    ``script_hashes()`` (asked once, at the first answer: they depend on the installed
    viser) with ``frame-ancestors`` = ``ancestors(scope)`` (:func:`dashboard_origins`)."""

    def __init__(
        self,
        app: ASGIApp,
        script_hashes: Callable[[], Sequence[str]],
        ancestors: Callable[[Scope], Sequence[str]],
    ) -> None:
        self.app = app
        self.script_hashes = script_hashes
        self.ancestors = ancestors
        self._hashes: tuple[str, ...] | None = None
        self._built: dict[tuple[str, ...], bytes] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        await self.app(scope, receive, _add_headers(send, _VIEWER, self._csp(scope)))

    def _csp(self, scope: Scope) -> bytes:
        if self._hashes is None:
            self._hashes = tuple(self.script_hashes())
        key = tuple(self.ancestors(scope))
        built = self._built.get(key)
        if built is None:
            if len(self._built) >= _CACHED:
                self._built.clear()
            built = self._built[key] = viser_csp(self._hashes, key).encode()
        return built
