"""Security headers on every HTTP answer (a pure ASGI middleware).

- ``X-Content-Type-Options: nosniff``: a browser never guesses a type (a telemetry CSV
  is never run as a script).
- ``Referrer-Policy: no-referrer``: URLs, which hold record ids, never leak to other
  sites.
- ``X-Frame-Options: DENY`` and CSP ``frame-ancestors 'none'``: no clickjacking.
- ``Cross-Origin-Opener-Policy: same-origin``.
- ``Content-Security-Policy``: ``CSP`` for everything the server serves, which suits a
  UI served from the server's own origin: scripts, styles, images and connections
  (REST and WebSockets, ``ws:``/``wss:`` to the same host) from ``'self'`` only;
  inline styles are allowed, inline scripts are not. ``EXOREHAB_CONTENT_SECURITY_POLICY``
  replaces it. The OpenAPI pages (``/docs``, ``/redoc``) get ``DOCS_CSP``: FastAPI's
  pages load Swagger UI / ReDoc from the jsDelivr CDN with an inline bootstrap script.
- No ``Strict-Transport-Security`` here: the server speaks plain HTTP behind the TLS
  proxy, which sets it (``deploy/Caddyfile``).

The server sets no cookies (it uses bearer tokens), so there are no cookie flags to set;
``tests/deploy/test_security.py`` checks that no answer carries ``Set-Cookie``.

Imports nothing from the project.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

__all__ = ["CSP", "DOCS_CSP", "DOCS_PATHS", "SecurityHeadersMiddleware"]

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


class SecurityHeadersMiddleware:
    def __init__(self, app: ASGIApp, csp: str = "") -> None:
        self.app = app
        self.csp = (csp or CSP).encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = str(scope.get("path", ""))
        docs = any(path == p or path.startswith(p + "/") for p in DOCS_PATHS)
        csp = DOCS_CSP.encode() if docs else self.csp

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                for name, value in [*_STATIC, (b"content-security-policy", csp)]:
                    if name not in present:  # an endpoint's own choice wins
                        headers.append((name, value))
                message["headers"] = headers
            await send(message)

        await self.app(scope, receive, send_with_headers)
