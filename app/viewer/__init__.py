"""The 3D view: viser servers in their own process, reached only through the dashboard.

- ``process``: the **viewer process** (``python -m app.viewer.process``), spawned and
  supervised by the web server (:class:`app.viewer.remote.ViewerProcess`). It owns the
  hub and every viser server (127.0.0.1, free ports), and reads session frames from the
  runtime supervisor directly, as an ``observer`` client (``frames``). It imports no
  web framework and no database;
- ``hub`` (viewer process): :class:`ViewerHub`, the set of views (one per watched
  session, one per previewed exercise) and their caps;
- ``scene`` (viewer process): one arm in a viser scene (measured arm, ghost at the
  reference, handle trail, joint-limit markers), posed by Pinocchio kinematics;
- ``frames`` (viewer process): :class:`RuntimeFrames`, the runtime's frames and session
  liveness, as the runtime pushes them to an observer;
- ``remote`` (web process): :class:`ViewerProcess`, the web side's handle on the viewer
  process over a local control channel (open a view, release it, list views);
- ``client`` (web process): viser's client page, served at ``/viser/``, and the hashes of
  its inline scripts for its narrow Content-Security-Policy (found without importing
  viser);
- ``listener`` (web process): :class:`ViewerListener`, the 3D view's own origin (a second
  uvicorn server of the dashboard's process, ``EXOREHAB_VIEWER_PORT``), serving the routes
  of ``app.server.routers.viewer``: ``GET /viser/`` and the authorised WebSocket relays
  ``/api/v1/sessions/{id}/viser`` and ``/api/v1/exercises/{id}/viser``.

The web process imports no viser: this package's ``__init__`` imports nothing, so that
``app.viewer.remote`` and ``app.viewer.client`` stay light.
"""
