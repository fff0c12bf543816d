"""The 3D view's own listener: a second uvicorn server in the dashboard's process, on
``EXOREHAB_VIEWER_PORT`` (0: a free port, read back), serving only the viewer app
(``app.server.routers.viewer.create_viewer_app``: viser's page at ``/viser/`` and the
WebSocket relays ``/api/v1/{sessions|exercises}/{id}/viser``).

Why another origin (issue 10, "STOP waits behind the 3D view"): a same-origin iframe
shares the page's renderer process and main thread, so with software WebGL the page
stalled for seconds and a STOP click waited. A frame from another origin whose answers
carry ``Origin-Agent-Cluster: ?1`` (``app.server.headers.ViewerHeadersMiddleware``) is
put in its own renderer process by Chromium even without site isolation; the figures
are in ``static/js/viewer.js``.

It runs in a thread with its own event loop (``lifespan="off"``: the dashboard's lifespan
owns the database, the runtime and the hub, which the viewer app shares through the
dashboard's ``app.state``), so relaying viser's frames never queues behind the
dashboard's REST requests either. It is started and stopped by the dashboard's lifespan
(``app.server.app._start_runtime`` / ``_stop_runtime``). The socket is bound by
:meth:`ViewerListener.bind` (a port in use is an error at start-up, in the caller), then
handed to uvicorn.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from typing import Any

__all__ = ["ViewerListener"]

START_S = 15.0  # [s] for uvicorn to start serving on the bound socket
STOP_S = 10.0  # [s] for it to close its connections and end


class ViewerListener:
    """uvicorn serving ``app`` on ``host:port`` in a daemon thread."""

    def __init__(
        self, app: Any, host: str, port: int, trusted_proxies: list[str] | None = None
    ) -> None:
        self.app = app
        # whose X-Forwarded-Proto/-For uvicorn believes: EXOREHAB_TRUSTED_PROXIES, as the
        # dashboard's (app.server.app); never uvicorn's own FORWARDED_ALLOW_IPS default
        self.trusted_proxies = ["127.0.0.1", "::1"] if trusted_proxies is None else trusted_proxies
        self.host = host
        self.requested_port = port
        self.port = 0  # the bound port, once bound
        self._sock: socket.socket | None = None
        self._server: Any = None
        self._thread: threading.Thread | None = None

    def bind(self) -> int:
        """Bind the listening socket (``OSError`` if the port is taken); the port."""
        if self._sock is None:
            family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
            host = self.host.strip("[]")
            self._sock = socket.create_server((host, self.requested_port), family=family)
            self.port = int(self._sock.getsockname()[1])
        return self.port

    def start(self) -> None:
        import uvicorn

        self.bind()
        config = uvicorn.Config(
            self.app,
            lifespan="off",
            forwarded_allow_ips=self.trusted_proxies,
            log_config=None,  # the dashboard's logging (token redaction included)
            access_log=False,  # as `exorehab serve`: the app logs one line per request
            server_header=False,  # as `exorehab serve`: no `server: uvicorn` banner
            timeout_graceful_shutdown=3,
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run,
            kwargs={"sockets": [self._sock]},
            name="viewer-listener",
            daemon=True,
        )
        self._thread.start()
        deadline = time.monotonic() + START_S
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"the 3D view's listener did not start on port {self.port}")
            time.sleep(0.01)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(STOP_S)
            self._thread = None
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None
