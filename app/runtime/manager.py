"""The server side of the runtime: one supervised control process per session.

:class:`RuntimeManager` implements the server's ``Runtime`` protocol (``start``,
``stop``, ``ready``). For each live session a :class:`SessionProcess` owns

- the control process (``multiprocessing``, spawn: its own interpreter and GIL, so
  web traffic and viser cannot delay the 1 kHz loop — ``architecture.md`` measured a
  p99 of 0.3 → 2.2 ms when they share one);
- the shared-memory frame ring, read by a supervisor thread every 10 ms: decimated
  to 100 Hz into the telemetry file (to the OS every 0.5 s, fsync every 5 s: disk
  syncs stall the real-time loop on this VM), and kept in a short buffer
  for the ~30 Hz WebSocket stream;
- the heartbeat (every 100 ms, its own thread, so no database commit or disk sync
  can delay it), and the watch on the process: if it dies, the session is
  ``faulted`` with the reason.

State changes are written to the database as they happen, with an audit entry.
At start-up, sessions the database still shows as live (the server died under them)
become ``aborted``: nothing moves until a therapist re-arms and starts.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

from ..server.db import make_engine, make_sessionmaker
from ..server.models import AuditEntry, TherapySession, utcnow
from ..server.settings import Settings
from . import worker
from .cpu import resolve_rt_cpu
from .spec import SessionSpec
from .telemetry import FrameRing, TelemetryFile

__all__ = ["ACTIONS", "IllegalTransition", "RuntimeManager", "SessionProcess", "loop_health"]

log = logging.getLogger("exorehab.runtime")

LIVE = ("armed", "running", "paused")
TERMINAL_OK = ("completed",)
ACTIONS: dict[str, tuple[str, ...]] = {
    "start": ("idle", "armed"),
    "pause": ("running",),
    "resume": ("paused",),
    "stop": ("armed", "running", "paused"),
    "estop": ("idle", "armed", "running", "paused", "completed", "stopped", "faulted", "aborted"),
    "rearm": ("stopped", "faulted", "aborted"),
}
N = 7
DECIMATE = 10  # 1 kHz → 100 Hz in the file and the stream


def loop_health(old: dict[str, Any] | None, status: dict[str, Any]) -> dict[str, Any]:
    """A session's ``loop_health`` record (stored, and answered by the API) updated
    with a control-process status that carries ``loop`` statistics."""
    return {
        **(old or {}),
        **status["loop"],
        "q": status.get("q"),
        "t": status.get("t"),
        "sched": status.get("sched"),  # fifo | other
        "cpu": status.get("cpu"),  # the pinned CPU, or None
        "latched": bool(status.get("latched")),
    }


class IllegalTransition(Exception):
    """An action not allowed in the session's state (the API answers 409)."""


class RuntimeUnavailable(Exception):
    """The control process could not be started or did not answer (the API answers 503)."""


class SessionProcess:
    """One session's control process and its supervisor thread."""

    def __init__(self, manager: RuntimeManager, spec: SessionSpec, telemetry: Path) -> None:
        self.manager, self.spec, self.id = manager, spec, spec.session_id
        self.ring = FrameRing(N)
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(
            target=worker.main,
            args=(child, spec, self.ring.name, N),
            name=f"exorehab-session-{self.id}",
            daemon=True,
        )
        self.file = TelemetryFile(telemetry, N, 1e-3, DECIMATE)
        self.status: dict[str, Any] = {"state": "idle"}
        self.state = "idle"
        self.error: str | None = None
        self.frames: deque[tuple[int, list[float]]] = deque(maxlen=600)  # 6 s at 100 Hz
        self._frame_no = 0
        self._decim = 0
        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.proc.start()
        child.close()
        self.thread = threading.Thread(
            target=self._supervise, name=f"supervise-{self.id}", daemon=True
        )
        self.thread.start()
        # the heartbeat has a thread of its own: the supervisor's database commits and
        # telemetry syncs can block for hundreds of ms on a loaded disk (a CI run lost a
        # session to "heartbeat lost" while they shared one thread)
        self.beat = threading.Thread(target=self._beat, name=f"heartbeat-{self.id}", daemon=True)
        self.beat.start()

    # ---------------------------------------------------------------- commands
    def send(self, cmd: str, **kw: Any) -> None:
        with self._lock:
            self.conn.send({"cmd": cmd, **kw})

    def wait_for(self, states: tuple[str, ...], timeout: float) -> str:
        """Block until the process reports one of ``states`` (or an error/exit)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while self.state not in states and self.error is None and self.proc.is_alive():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._changed.wait(min(left, 0.1))
        return self.state

    # ---------------------------------------------------------------- supervision
    def _beat(self) -> None:
        """Every 100 ms, while the process lives: it brakes and exits without them."""
        while not self._stop.is_set() and self.proc.is_alive():
            with contextlib.suppress(OSError, BrokenPipeError):
                self.send("hb")
            self._stop.wait(0.1)

    def _supervise(self) -> None:
        last_flush = 0.0
        last_sync = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                with contextlib.suppress(EOFError, OSError):
                    while self.conn.poll():
                        self._on_message(self.conn.recv())
                self._pump_frames()
                if now - last_flush >= 0.5:
                    self.file.flush(sync=now - last_sync >= 5.0)
                    last_flush = now
                    if now - last_sync >= 5.0:
                        last_sync = now
                if not self.proc.is_alive():
                    with contextlib.suppress(EOFError, OSError):
                        while self.conn.poll():
                            self._on_message(self.conn.recv())
                    self._pump_frames()
                    if self.state in LIVE and self.error is None:
                        self._on_message(
                            {
                                "type": "state",
                                "state": "faulted",
                                "fault": "the control process ended unexpectedly",
                            }
                        )
                    break
                time.sleep(0.01)
        finally:
            self.file.close()
            with self._changed:
                self._changed.notify_all()

    def _pump_frames(self) -> None:
        frames = self.ring.read_new()
        if frames.size == 0:
            return
        self.file.append(frames)
        for row in frames:
            if self._decim % DECIMATE == 0:
                self.frames.append((self._frame_no, row.tolist()))
                self._frame_no += 1
            self._decim += 1

    def _on_message(self, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        if kind == "error":
            self.error = msg["message"]
            self.manager.persist(
                self.id, {"state": "faulted", "fault": f"could not start: {self.error}"}
            )
            self.state = "faulted"
        elif kind == "status":
            old = self.state
            self.status = msg
            self.state = msg["state"]
            if old != self.state:
                self.manager.persist(self.id, msg, transition=(old, self.state))
            else:
                self.manager.persist(self.id, msg, quiet=True)
        with self._changed:
            self._changed.notify_all()

    # ---------------------------------------------------------------- shutdown
    def close(self, timeout: float = 3.0) -> None:
        """Torque off and end the process (server shutdown or session finished)."""
        with contextlib.suppress(Exception):
            if self.proc.is_alive():
                self.send("estop", who="server shutdown")
                self.send("shutdown")
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        self._stop.set()
        self.thread.join(timeout)
        self.beat.join(timeout)
        self.ring.close()


class RuntimeManager:
    """The server's control runtime (see the module docstring)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        # resolved once, before ``exorehab serve`` keeps itself off that CPU
        self.rt_cpu = resolve_rt_cpu(settings.rt_cpu)
        self.sessions: dict[int, SessionProcess] = {}
        self._lock = threading.Lock()
        self._started = False
        self._db_lock = threading.Lock()
        self._last_quiet: dict[int, float] = {}
        self.faults_total = 0  # for /metrics
        self.estops_total = 0

    # ---------------------------------------------------------------- Runtime protocol
    def start(self) -> None:
        self.engine = make_engine(self.settings.database_url)
        self.sessionmaker = make_sessionmaker(self.engine)
        self.recover()
        self._started = True

    def stop(self) -> None:
        with self._lock:
            procs = list(self.sessions.values())
            self.sessions.clear()
        for p in procs:
            p.close()
        self._started = False
        with contextlib.suppress(Exception):
            self.engine.dispose()

    def ready(self) -> bool:
        return self._started

    # ---------------------------------------------------------------- recovery
    def recover(self) -> int:
        """Sessions left live by a crash become ``aborted`` (returns how many)."""
        with self.sessionmaker() as db:
            rows = db.query(TherapySession).filter(TherapySession.state.in_(LIVE)).all()
            for r in rows:
                was = r.state
                r.state = "aborted"
                r.fault = (
                    f"the server stopped while the session was {was}; "
                    "nothing moves until it is re-armed"
                )
                r.ended_at = utcnow()
                db.add(
                    AuditEntry(
                        user_id=None,
                        action="session.aborted",
                        target=f"session:{r.id}",
                        detail={"was": was},
                    )
                )
            db.commit()
            return len(rows)

    # ---------------------------------------------------------------- persistence
    def telemetry_path(self, session_id: int) -> Path:
        return Path(self.settings.data_dir) / "telemetry" / f"session-{session_id}"

    def persist(
        self,
        session_id: int,
        status: dict[str, Any],
        transition: tuple[str, str] | None = None,
        quiet: bool = False,
    ) -> None:
        """Write the session's state/progress/health (transitions at once, status every 2 s)."""
        now = time.monotonic()
        if quiet and now - self._last_quiet.get(session_id, 0.0) < 2.0:
            return  # each commit is an fsync, which stalls the loop on this VM
        self._last_quiet[session_id] = now
        with self._db_lock, self.sessionmaker() as db:
            row = db.get(TherapySession, session_id)
            if row is None:
                return
            if "state" in status and row.state != status["state"]:
                row.state = status["state"]
            if status.get("fault") is not None or status.get("state") in ("armed", "running"):
                row.fault = status.get("fault")
            for key in ("progress", "exercise_index", "repetition"):
                if status.get(key) is not None:
                    setattr(row, key, status[key])
            if status.get("loop") is not None:
                row.loop_health = loop_health(row.loop_health, status)
            if status.get("metrics") is not None:
                row.metrics = status["metrics"]
            if transition is not None:
                old, new = transition
                if new == "faulted":
                    self.faults_total += 1
                if new == "stopped" and status.get("latched"):
                    self.estops_total += 1
                if new == "running" and row.started_at is None:
                    row.started_at = utcnow()
                if new in ("completed", "stopped", "faulted"):
                    row.ended_at = utcnow()
                db.add(
                    AuditEntry(
                        user_id=None,
                        action=f"session.{new}",
                        target=f"session:{session_id}",
                        detail={"from": old, "fault": status.get("fault")},
                    )
                )
            db.commit()

    # ---------------------------------------------------------------- control
    def get(self, session_id: int) -> SessionProcess | None:
        return self.sessions.get(session_id)

    def launch(self, spec: SessionSpec, timeout: float = 60.0) -> SessionProcess:
        """Start the control process and wait until it is ``armed``."""
        if not self._started:
            raise RuntimeUnavailable("the control runtime is not running")
        with self._lock:
            old = self.sessions.pop(spec.session_id, None)
        if old is not None:
            old.close()
        path = self.telemetry_path(spec.session_id)
        proc = SessionProcess(self, spec, path)
        with self._lock:
            self.sessions[spec.session_id] = proc
        state = proc.wait_for(("armed", "faulted"), timeout)
        if state != "armed":
            why = proc.error or f"the control process did not arm (state {state})"
            proc.close()
            with self._lock:
                self.sessions.pop(spec.session_id, None)
            raise RuntimeUnavailable(why)
        return proc

    def command(
        self, session_id: int, action: str, who: str = "operator", timeout: float = 5.0
    ) -> str:
        """Send ``action`` to a live session and wait for its effect; return the state."""
        proc = self.get(session_id)
        if proc is None or not proc.proc.is_alive():
            raise RuntimeUnavailable("the session has no live control process")
        expect = {
            "start": ("running", "completed", "faulted"),
            "pause": ("paused",),
            "resume": ("running",),
            "stop": ("stopped", "faulted"),
            "estop": ("stopped",),
            "rearm": ("armed",),
        }[action]
        proc.send(action, who=who)
        return proc.wait_for(expect, timeout)

    def frames_since(self, session_id: int, after: int) -> tuple[int, list[list[float]]]:
        """Decimated frames newer than ``after`` (for the stream): ``(last index, rows)``."""
        proc = self.get(session_id)
        if proc is None:
            return after, []
        rows = [(k, r) for k, r in list(proc.frames) if k > after]
        return (rows[-1][0] if rows else after), [r for _, r in rows]
