"""Security headers on every HTTP answer (a pure ASGI middleware).

- ``X-Content-Type-Options: nosniff``: a browser never guesses a type (a telemetry CSV
  is never run as a script).
- ``Referrer-Policy: no-referrer``: URLs, which hold record ids, never leak to other
  sites.
- ``X-Frame-Options: DENY`` and CSP ``frame-ancestors 'none'``: no clickjacking.
  The one exception is viser's client at ``/viser/`` (``VISER_PATH``), which the
  dashboard embeds in an iframe of its own origin: see below.
- ``Cross-Origin-Opener-Policy: same-origin``.
- ``Content-Security-Policy``: ``CSP`` for everything the server serves, which suits a
  UI served from the server's own origin: scripts, styles, images and connections
  (REST and WebSockets, ``ws:``/``wss:`` to the same host) from ``'self'`` only;
  inline styles are allowed, inline scripts are not. ``EXOREHAB_CONTENT_SECURITY_POLICY``
  replaces it. The OpenAPI pages (``/docs``, ``/redoc``) get ``DOCS_CSP``: FastAPI's
  pages load Swagger UI / ReDoc from the jsDelivr CDN with an inline bootstrap script.
- ``/viser/`` (viser's 3D client, ``app.viewer.client``) gets :func:`viser_csp`, narrow
  and of its own: ``frame-ancestors 'self'`` with ``X-Frame-Options: SAMEORIGIN`` (only
  the dashboard's own pages may frame it); its two inline scripts by SHA-256 hash (never
  ``'unsafe-inline'`` for scripts), ``'wasm-unsafe-eval'`` for its zstd decoder, inline
  styles, ``blob:`` workers, and nothing from any other host. The hashes depend on the
  installed viser, so the app passes a function that computes them
  (``SecurityHeadersMiddleware(viser_csp=...)``); without one, ``/viser/`` gets the
  strict ``CSP`` like everything else.
- **STOP on another origin** (issue 10): the dashboard posts STOP to the session's
  ``estop_url``, the control runtime's own listener. When that URL is absolute (its own
  host or port: ``http://127.0.0.1:8001/estop/12``), the page's ``connect-src`` must
  allow that origin: :func:`csp` builds the policy with extra connect origins
  (:func:`origin_of` turns a URL into one), and the middleware's ``connect_extra`` is a
  function asked on every answer (the listener may bind its port after the app is
  made); its origins join ``connect-src`` of every page but ``/docs`` and ``/viser/``.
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
    "VISER_PATH",
    "SecurityHeadersMiddleware",
    "csp",
    "origin_of",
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
        raise ValueError(f"not an http(s) origin for the e-stop listener: {url!r}")
    scheme, host, port = m.groups()
    if port is None:
        return origin
    if not 0 < int(port) <= 65535:
        raise ValueError(f"bad port in {url!r}")
    default = {"http": 80, "https": 443}[scheme]
    return f"{scheme}://{host}" if int(port) == default else f"{scheme}://{host}:{int(port)}"


def csp(connect_extra: Sequence[str] = ()) -> str:
    """``CSP`` with ``connect_extra`` (origins, e.g. ``origin_of(estop_url)``) added to
    ``connect-src``: the page may POST STOP to the runtime's listener there."""
    extra = []
    for origin in connect_extra:
        if origin_of(origin) != origin:
            raise ValueError(f"connect_extra takes origins (scheme://host[:port]), got {origin!r}")
        if origin not in extra:
            extra.append(origin)
    if not extra:
        return CSP
    return CSP.replace("connect-src 'self';", f"connect-src 'self' {' '.join(extra)};")


VISER_PATH = "/viser"


def viser_csp(script_hashes: Sequence[str]) -> str:
    """The policy of ``/viser/``: ``script_hashes`` are CSP hash sources (``'sha256-…'``)
    of the page's inline scripts; everything else from ``'self'`` only."""
    if not script_hashes or not all(
        h.startswith("'sha256-") and h.endswith("'") for h in script_hashes
    ):
        raise ValueError(f"viser_csp needs 'sha256-...' hash sources, got {list(script_hashes)}")
    return (
        f"default-src 'self'; script-src 'self' {' '.join(script_hashes)} 'wasm-unsafe-eval'; "
        "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
        "font-src 'self' data:; connect-src 'self' data: blob:; worker-src 'self' blob:; "
        "object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors 'self'"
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
_FRAMED = [
    (name, b"SAMEORIGIN" if name == b"x-frame-options" else value) for name, value in _STATIC
]


class SecurityHeadersMiddleware:
    def __init__(
        self,
        app: ASGIApp,
        csp: str = "",
        viser_csp: Callable[[], str] | None = None,
        connect_extra: Callable[[], Sequence[str]] | None = None,
    ) -> None:
        self.app = app
        self.explicit = bool(csp)  # EXOREHAB_CONTENT_SECURITY_POLICY: taken as written
        self.csp = (csp or CSP).encode()
        self.connect_extra = connect_extra  # e.g. lambda: [origin of the e-stop listener]
        self._with_extra: tuple[tuple[str, ...], bytes] = ((), self.csp)
        self.viser_csp = viser_csp  # called on the first /viser/ answer, then kept
        self._viser: bytes | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = str(scope.get("path", ""))
        docs = any(path == p or path.startswith(p + "/") for p in DOCS_PATHS)
        framed = self.viser_csp is not None and (
            path == VISER_PATH or path.startswith(VISER_PATH + "/")
        )
        csp = DOCS_CSP.encode() if docs else self._page_csp()
        fixed = _STATIC
        if framed:
            if self._viser is None and self.viser_csp is not None:
                self._viser = self.viser_csp().encode()
            csp, fixed = self._viser or self.csp, _FRAMED

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                for name, value in [*fixed, (b"content-security-policy", csp)]:
                    if name not in present:  # an endpoint's own choice wins
                        headers.append((name, value))
                message["headers"] = headers
            await send(message)

        await self.app(scope, receive, send_with_headers)

    def _page_csp(self) -> bytes:
        if self.explicit or self.connect_extra is None:
            return self.csp
        extra = tuple(o for o in self.connect_extra() if o)
        if extra != self._with_extra[0]:  # built once per value
            self._with_extra = (extra, csp(extra).encode())
        return self._with_extra[1]
