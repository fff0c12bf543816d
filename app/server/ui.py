"""The therapist's browser UI: the files of ``static/`` served at ``/`` (issue 5).

The UI is plain HTML, CSS and ES modules, with no build step; the server only serves
the files. Where they are:

- ``EXOREHAB_STATIC_DIR`` (``Settings.static_dir``) when it is set: the image copies
  ``static/`` to ``/opt/exorehab/static`` and sets it there (a non-editable install
  has no source tree to find it in);
- otherwise the ``static/`` folder of the source tree (an editable install or a bare
  checkout), if it holds an ``index.html``;
- otherwise there is no UI: the API alone is served (and ``/`` is a JSON 404).

The UI is the router's fallback (``app.router.default``): it answers only what no
route matched, whenever the route was added, and never under ``/api``: an unknown API
path stays FastAPI's JSON 404, and a wrong method on an API route stays its 405.
Files go out with ``Cache-Control: no-cache`` (the browser revalidates each time, so
an upgraded server never runs yesterday's scripts; unchanged files answer 304), and
with the security headers of ``headers`` like every answer.

Imports nothing from the project.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from starlette.responses import Response
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Receive, Scope, Send

__all__ = ["SOURCE_STATIC", "mount_ui", "ui_dir"]

SOURCE_STATIC = Path(__file__).resolve().parents[2] / "static"
"""``static/`` of the source tree (absent from a non-editable install)."""
RESERVED = ("/api",)
"""Prefixes the UI never answers: they belong to the API, found or not."""

log = logging.getLogger("exorehab.ui")


def ui_dir(configured: Path | None) -> Path | None:
    """Where the UI's files are (see the module's docstring), or ``None``."""
    if configured is not None:
        return configured
    return SOURCE_STATIC if (SOURCE_STATIC / "index.html").is_file() else None


class _UiFiles(StaticFiles):
    def file_response(self, *args: Any, **kwargs: Any) -> Response:
        response = super().file_response(*args, **kwargs)
        response.headers.setdefault("Cache-Control", "no-cache")
        return response


class _Fallback:
    """What no route matched: a UI file over HTTP outside ``RESERVED``, else a 404."""

    def __init__(self, files: ASGIApp, not_found: ASGIApp) -> None:
        self.files = files
        self.not_found = not_found

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = str(scope.get("path", ""))
        reserved = any(path == p or path.startswith(p + "/") for p in RESERVED)
        if scope["type"] == "http" and not reserved:
            await self.files(scope, receive, send)
        else:
            await self.not_found(scope, receive, send)


def mount_ui(app: FastAPI, configured: Path | None) -> Path | None:
    """Serve the UI at ``/`` for whatever no route answers; return its folder."""
    directory = ui_dir(configured)
    if directory is None:
        log.warning("no browser UI: set EXOREHAB_STATIC_DIR to the folder of index.html")
        return None
    app.router.default = _Fallback(_UiFiles(directory=directory, html=True), app.router.default)
    return directory
