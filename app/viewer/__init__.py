"""The 3D view: viser servers in the dashboard's process, reached only through it.

- ``scene``: one arm in a viser scene (measured arm, ghost at the reference, handle
  trail, joint-limit markers), posed by Pinocchio kinematics in batched updates;
- ``hub``: :class:`ViewerHub`, the lifespan-managed set of views (one per watched
  session, one per previewed exercise), each a viser server on 127.0.0.1;
- ``client``: viser's client page, served at ``/viser/``, and the hashes of its
  inline scripts for its narrow Content-Security-Policy;
- ``listener``: :class:`ViewerListener`, the 3D view's own origin (a second uvicorn
  server of the dashboard's process, ``EXOREHAB_VIEWER_PORT``), serving the routes of
  ``app.server.routers.viewer``: ``GET /viser/`` and the authorised WebSocket relays
  ``/api/v1/sessions/{id}/viser`` and ``/api/v1/exercises/{id}/viser`` (the URL
  contract is in its docstring; ``static/js/viewer.js`` builds it).

The views run in the server process, never in a control process: they only read the
frames the runtime's supervisor already copied out of the shared-memory ring.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..server.headers import viser_csp
from .client import script_hashes
from .hub import SessionSetup, ViewerError, ViewerHub

__all__ = ["SessionSetup", "ViewerError", "ViewerHub", "viser_csp_of_client"]


def viser_csp_of_client(frame_ancestors: Sequence[str] = ()) -> str:
    """The Content-Security-Policy of ``/viser/`` for the installed viser client, framed
    by ``frame_ancestors`` (origins) only."""
    return viser_csp(script_hashes(), frame_ancestors)
