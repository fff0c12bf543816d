"""The web side's handle on the runtime: a client of the supervisor process.

:class:`RuntimeManager` implements the server's ``Runtime`` protocol (``start``,
``stop``, ``ready``). ``start`` spawns the runtime supervisor
(``python -m app.runtime.supervisor``, :mod:`app.runtime.supervisor`) with its
configuration on stdin, connects to its socket (:mod:`app.runtime.protocol`), and
keeps

- a **reader** thread: answers to requests, and the events the runtime pushes
  (status, frames, journal entries, ended), kept per session in :class:`LiveSession`;
- a **heartbeat** thread: ``hb`` every 0.5 s (the runtime stops moving sessions when
  it hears nothing for ``EXOREHAB_WEB_TIMEOUT_S``);
- a **dispatcher** thread calling the server's listeners (database persistence,
  ``app.server.runtime_sync``) with every event, so a slow database delays nothing
  but itself.

If the runtime process dies, the listeners are told (``{"ev": "runtime_lost"}``; the
server marks live sessions ``aborted``) and a new runtime is started.

Imports nothing from ``app.server``: ``settings`` is any object with the
``Settings`` attributes it reads.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import queue
import secrets
import shutil
import subprocess
import tempfile
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from pathlib import Path
from typing import Any

from .child import ChildDidNotStart, greet, spawn
from .cpu import realtime_capacity, resolve_rt_cpu
from .protocol import VERSION, LineReader, ProtocolError, encode
from .spec import SessionSpec, spec_to_dict
from .states import ACTIONS

__all__ = [
    "ACTIONS",
    "IllegalTransition",
    "LeaseConflict",
    "LiveSession",
    "Refusal",
    "RuntimeManager",
    "RuntimeUnavailable",
    "SessionEnded",
    "loop_health",
]

log = logging.getLogger("exorehab.runtime")

HEARTBEAT_S = 0.5
TICK_S = 2.0  # an idle dispatcher still calls the listeners this often ({"ev": "tick"})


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
        # the last fault's reason (app.reasons), kept like the record's last fault
        **({"fault_reason": status["fault_reason"]} if status.get("fault_reason") else {}),
        # the assistive level in force (a live change included): a re-launch goes on at it
        **(
            {"assistance": status["assistance"]["level"]}
            if isinstance(status.get("assistance"), dict)
            else {}
        ),
    }


class Refusal(Exception):
    """The runtime's refusal: its words, and ``facts`` (its parts, for a caller who
    words it in another language): an illegal transition's ``action``, ``state`` and
    ``allowed`` states; a lease conflict's ``target``, ``holder`` and ``state``."""

    def __init__(self, message: str = "", facts: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.facts: dict[str, Any] = dict(facts or {})


class IllegalTransition(Refusal):
    """An action not allowed in the session's state (the API answers 409)."""


class LeaseConflict(Refusal):
    """The session's robot is leased by another session (the API answers 409)."""


class RuntimeUnavailable(Refusal):
    """The runtime or the control process could not do it (the API answers 503)."""


class SessionEnded(RuntimeUnavailable):
    """The session has no live control process any more: it ended (its braked linger
    ran out, say) between the web side's look and the runtime's. Nothing drives the arm;
    a re-arm is then a new launch (``app.server.routers.sessions.act``)."""


_ERRORS: dict[str, type[Refusal]] = {
    "illegal": IllegalTransition,
    "conflict": LeaseConflict,
    "ended": SessionEnded,
}


class LiveSession:
    """What the web side knows of one session in the runtime (updated by events)."""

    def __init__(self, session_id: int) -> None:
        self.id = session_id
        self.status: dict[str, Any] = {"state": "idle"}
        self.alive = True
        self.ended = threading.Event()  # its control process exited (telemetry closed)
        self.frames: deque[tuple[int, list[float]]] = deque(maxlen=600)  # 6 s at 100 Hz

    @property
    def state(self) -> str:
        return str(self.status.get("state", "idle"))

    @property
    def pid(self) -> int | None:
        pid = self.status.get("pid")
        return int(pid) if isinstance(pid, int) else None


class RuntimeManager:
    """The server's control runtime (see the module docstring)."""

    def __init__(self, settings: Any) -> None:
        self.settings = settings
        # resolved once, before ``exorehab serve`` keeps itself off that CPU
        self.rt_cpu = resolve_rt_cpu(settings.rt_cpu)
        self.sessions: dict[int, LiveSession] = {}
        self.listeners: list[Callable[[dict[str, Any]], None]] = []
        self.proc: subprocess.Popen[bytes] | None = None
        self.estop_port = 0
        # the runtime's socket and key, for its observers (the 3D viewer process)
        self.endpoint: tuple[str, str] | None = None
        self.journal_floor = 0  # the highest journal seq stored or seen (app.runtime.journal)
        self.faults_total = 0  # for /metrics
        self.estops_total = 0
        self._sock: Any = None
        self._send_lock = threading.Lock()
        self._ids = itertools.count(1)
        self._waiting: dict[int, Future[dict[str, Any]]] = {}
        self._events: queue.Queue[dict[str, Any] | None] = queue.Queue()
        self._stopping = threading.Event()
        self._connected = threading.Event()
        self._dir: str | None = None
        self._started = False
        self._lock = threading.Lock()

    # ---------------------------------------------------------------- Runtime protocol
    def start(self) -> None:
        self._stopping.clear()
        self._spawn()
        threading.Thread(target=self._dispatch, name="runtime-dispatch", daemon=True).start()
        threading.Thread(target=self._beat, name="runtime-heartbeat", daemon=True).start()
        self._started = True

    def stop(self) -> None:
        self._stopping.set()
        self._started = False
        with contextlib.suppress(OSError, AttributeError):
            self._sock.close()
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.terminate()  # the runtime stops every control process (torque off)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        self._events.put(None)
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)

    def ready(self) -> bool:
        return self._started and self._connected.is_set()

    def subscribe(self, listener: Callable[[dict[str, Any]], None]) -> None:
        """``listener(event)`` for every runtime event, from one dispatcher thread."""
        self.listeners.append(listener)

    # ---------------------------------------------------------------- the process
    def _config(self, address: str, key: str) -> dict[str, Any]:
        s = self.settings
        origins = [f"http://{s.host}:{s.port}", f"http://localhost:{s.port}", *s.cors_origins]
        return {
            "address": address,
            "key": key,
            "data_dir": str(s.data_dir),
            "secret": s.secret,
            "estop_host": s.estop_host,
            "estop_port": s.estop_port,
            "allowed_origins": origins,
            "web_timeout_s": s.web_timeout_s,
            "parent_pid": os.getpid(),
            "journal_floor": self.journal_floor,
            "max_realtime": realtime_capacity(s.max_realtime_sessions),
        }

    def _spawn(self, timeout: float = 60.0) -> None:
        self._dir = tempfile.mkdtemp(prefix="exorehab-rt-")  # 0700: only this user
        address = f"unix:{self._dir}/runtime.sock"
        key = secrets.token_urlsafe(32)
        try:
            proc, ready = spawn("app.runtime.supervisor", self._config(address, key), timeout)
        except ChildDidNotStart:
            raise RuntimeUnavailable("the control runtime did not start") from None
        self.proc = proc
        self.endpoint = (address, key)
        self.estop_port = int(ready["estop_port"])
        try:
            sock, lines, _ = greet(
                address, {"op": "hello", "v": VERSION, "key": key, "role": "web"}
            )
        except ChildDidNotStart:
            raise RuntimeUnavailable("the control runtime refused the connection") from None
        self._sock = sock
        self._connected.set()
        threading.Thread(
            target=self._read, args=(lines, proc), name="runtime-read", daemon=True
        ).start()
        log.info("control runtime pid %d, e-stop listener on port %d", proc.pid, self.estop_port)

    def _read(self, lines: LineReader, proc: subprocess.Popen[bytes]) -> None:
        try:
            while True:
                msg = lines.read()
                if msg is None:
                    break
                if "re" in msg:
                    fut = self._waiting.pop(int(msg["re"]), None)
                    if fut is not None:
                        fut.set_result(msg)
                else:
                    self._on_event(msg)
        except (OSError, ProtocolError, ValueError) as exc:
            if not self._stopping.is_set():
                log.warning("runtime connection: %s", exc)
        self._connected.clear()
        for fut in list(self._waiting.values()):
            with contextlib.suppress(Exception):
                fut.set_result({"ok": False, "code": "unavailable", "error": "runtime gone"})
        self._waiting.clear()
        if not self._stopping.is_set():
            self._lost(proc)

    def _lost(self, proc: subprocess.Popen[bytes]) -> None:
        """The runtime died under us (or its connection did): tell the listeners, then
        start a new one. A runtime still alive without its connection has stopped its
        moving sessions by then (its web watchdog); it is ended first, since it holds
        the data directory's journal (one runtime per data directory)."""
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(5)
        if proc.poll() is None:
            proc.terminate()  # by its PID: the process this manager started
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        live = [s.id for s in self.sessions.values() if s.alive]
        for s in self.sessions.values():
            s.alive = False
        log.error("the control runtime ended (exit %s); sessions %s aborted", proc.poll(), live)
        self._events.put({"ev": "runtime_lost", "sessions": live, "exit": proc.poll()})
        while not self._stopping.is_set():
            try:
                self._spawn()
                return
            except Exception as exc:
                log.error("could not restart the control runtime: %s", exc)
                self._stopping.wait(2.0)

    def _beat(self) -> None:
        while not self._stopping.is_set():
            if self._connected.is_set():
                with contextlib.suppress(OSError, AttributeError):
                    self._send({"op": "hb"})
            self._stopping.wait(HEARTBEAT_S)

    def _send(self, msg: dict[str, Any]) -> None:
        with self._send_lock:
            self._sock.sendall(encode(msg))

    # ---------------------------------------------------------------- events
    def _on_event(self, msg: dict[str, Any]) -> None:
        ev = msg.get("ev")
        sid = msg.get("session")
        if ev in ("status", "ended") and isinstance(sid, int):
            with self._lock:
                live = self.sessions.get(sid)
                if live is None:
                    live = self.sessions[sid] = LiveSession(sid)
            live.status = msg["status"]
            live.alive = ev != "ended"
            if ev == "ended":
                live.ended.set()
            else:
                live.ended.clear()
        elif ev == "frames" and isinstance(sid, int):
            live = self.sessions.get(sid)
            if live is not None:
                first = int(msg["first"])
                for i, row in enumerate(msg["rows"]):
                    live.frames.append((first + i, row))
            return  # frames are not dispatched: only the stream and the views read them
        elif ev == "journal":
            self.journal_floor = max(self.journal_floor, int(msg["entry"].get("seq", 0)))
            kind = msg["entry"].get("event")
            if kind == "fault":
                self.faults_total += 1
            elif kind == "estop":
                self.estops_total += 1
        self._events.put(msg)  # status, ended, journal: to the listeners (the database)

    def _dispatch(self) -> None:
        while True:
            try:
                msg = self._events.get(timeout=TICK_S)
            except queue.Empty:
                msg = {"ev": "tick"}  # lets the listeners retry what they could not store
            if msg is None:
                return
            for fn in list(self.listeners):
                try:
                    fn(msg)
                except Exception:
                    log.exception("runtime event listener failed")

    # ---------------------------------------------------------------- requests
    def request(self, op: str, timeout: float = 10.0, **kw: Any) -> dict[str, Any]:
        if not self._connected.is_set():
            raise RuntimeUnavailable("the control runtime is not running")
        rid = next(self._ids)
        fut: Future[dict[str, Any]] = Future()
        self._waiting[rid] = fut
        try:
            self._send({"op": op, "id": rid, **kw})
            msg = fut.result(timeout)
        except FutureTimeout:
            raise RuntimeUnavailable(f"the control runtime did not answer {op!r}") from None
        except OSError as exc:
            raise RuntimeUnavailable(f"the control runtime is not reachable: {exc}") from None
        finally:
            self._waiting.pop(rid, None)
        if not msg.get("ok"):
            err = _ERRORS.get(str(msg.get("code")), RuntimeUnavailable)
            facts = msg.get("facts")
            raise err(str(msg.get("error")), facts if isinstance(facts, dict) else None)
        return msg

    def launch(
        self,
        spec: SessionSpec,
        action: str = "start",
        from_state: str | None = None,
        who: str | None = None,
        user_id: int | None = None,
    ) -> dict[str, Any]:
        """Start the session's control process (its lease first) and ``action`` it."""
        return self.request(
            "launch",
            timeout=120.0,
            spec=spec_to_dict(spec),
            action=action,
            from_state=from_state,
            who=who,
            user_id=user_id,
        )

    def command(
        self, session_id: int, action: str, who: str | None = None, user_id: int | None = None
    ) -> dict[str, Any]:
        """``action`` on a live session; ``{"state", "latched"}`` once it took effect."""
        return self.request(
            "command", timeout=15.0, session=session_id, action=action, who=who, user_id=user_id
        )

    def limits(
        self, session_id: int, lower_deg: list[float], upper_deg: list[float]
    ) -> dict[str, Any]:
        """Narrow a live session's position limits at once (only the narrowing applies);
        ``{"state", "lower_deg", "upper_deg"}``: what its safety layer now checks."""
        return self.request(
            "limits",
            timeout=15.0,
            session=session_id,
            lower_deg=list(lower_deg),
            upper_deg=list(upper_deg),
        )

    def assistance(
        self, session_id: int, level: float, who: str | None = None, user_id: int | None = None
    ) -> dict[str, Any]:
        """An assistive session's assistance level, changed live (journalled by the
        runtime); ``{"state", "level", "from"}`` once its control process uses it."""
        return self.request(
            "assistance", timeout=15.0, session=session_id, level=level, who=who, user_id=user_id
        )

    def journal_since(self, after: int) -> list[dict[str, Any]]:
        return list(self.request("journal", after=after)["entries"])

    # ---------------------------------------------------------------- reads
    def get(self, session_id: int) -> LiveSession | None:
        return self.sessions.get(session_id)

    def live(self, session_id: int) -> LiveSession | None:
        s = self.sessions.get(session_id)
        return s if s is not None and s.alive and self._connected.is_set() else None

    def telemetry_path(self, session_id: int) -> Path:
        return Path(self.settings.data_dir) / "telemetry" / f"session-{session_id}"

    def estop_url(self, session_id: int) -> str:
        """Where the dashboard posts STOP: the runtime's own listener."""
        public = (self.settings.estop_public_url or "").strip()
        if public == "/":  # the proxy routes /estop/* on the dashboard's own origin
            return f"/estop/{session_id}"
        base = public.rstrip("/")
        if not base:
            host = self.settings.estop_host
            host = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
            base = f"http://{host}:{self.estop_port}"
        return f"{base}/estop/{session_id}"

    def frames_since(self, session_id: int, after: int) -> tuple[int, list[list[float]]]:
        """Decimated frames newer than ``after`` (for the stream): ``(last index, rows)``."""
        live = self.sessions.get(session_id)
        if live is None:
            return after, []
        rows = [(k, r) for k, r in list(live.frames) if k > after]
        return (rows[-1][0] if rows else after), [r for _, r in rows]
