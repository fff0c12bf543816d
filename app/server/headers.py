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
- No ``Strict-Transport-Security`` here: the server speaks plain HTTP behind the TLS
  proxy, which sets it (``deploy/Caddyfile``).

The server sets no cookies (it uses bearer tokens), so there are no cookie flags to set;
``tests/deploy/test_security.py`` checks that no answer carries ``Set-Cookie``.

Imports nothing from the project.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, MutableMapping, Sequence
from typing import Any

__all__ = ["CSP", "DOCS_CSP", "DOCS_PATHS", "VISER_PATH", "SecurityHeadersMiddleware", "viser_csp"]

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
        self, app: ASGIApp, csp: str = "", viser_csp: Callable[[], str] | None = None
    ) -> None:
        self.app = app
        self.csp = (csp or CSP).encode()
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
        csp = DOCS_CSP.encode() if docs else self.csp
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
