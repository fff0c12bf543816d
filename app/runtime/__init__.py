"""The session runtime: one control process per session, supervised by the server.

- :mod:`app.runtime.spec` — what a session asks for (picklable, crosses the process
  boundary);
- :mod:`app.runtime.telemetry` — the shared-memory ring of full-rate frames and the
  decimated telemetry file;
- :mod:`app.runtime.worker` — the control process: ``read → safety → controller →
  safety → write`` at 1 kHz (:class:`app.runner.ControlLoop`), the session state
  machine, the heartbeat;
- :mod:`app.runtime.manager` — the server side: a supervisor thread per session that
  starts the process, relays commands, persists telemetry and state, and watches it.
"""
