"""The runtime supervisor: its own process, owning every session's control process.

``exorehab serve`` starts it (``python -m app.runtime.supervisor``, configuration on
stdin) before the web server; the web process is only a *client* of it over a local
socket (:mod:`app.runtime.protocol`). This process imports no web framework, no viser
and no database driver (``tests/runtime/test_supervisor_process.py`` checks
``sys.modules``): web load, a slow database or a busy 3D view cannot delay anything
here. It owns

- one control process per session (:class:`SessionProcess`: the 1 kHz loop + safety
  layer in ``app.runtime.worker``, spawned), its 100 ms heartbeat (own thread), its
  shared-memory frame ring and its telemetry file;
- the **leases** (:mod:`app.runtime.lease`): one session per robot target;
- the **journal** (:mod:`app.runtime.journal`) of every transition, fault and e-stop;
- the **e-stop listener** (:mod:`app.runtime.estop`), its own HTTP port;
- the **web watchdog**: a web client silent for ``web_timeout_s`` (default 2 s), or
  gone, makes a protective stop of every moving session, with the reason; a web
  process that only stalls for less faults nothing.

Actions on one session are serialised (a lock per session) and idempotent: any
number of concurrent starts gives exactly one control process.

If this process dies, each control process sees its pipe break (or its heartbeat
stop) and turns torque off at once; if the web process dies, this one stops the
moving sessions, waits for their torque to be off, and exits.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing as mp
import os
import queue
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from ..reasons import N_, Reason
from .child import pid_alive, read_config
from .entry import control_process
from .journal import Journal
from .lease import LeaseHeld, Leases, normalise_target
from .protocol import VERSION, LineReader, ProtocolError, encode, listen
from .spec import SessionSpec, spec_from_dict
from .states import ACTIONS, EXPECT, LIVE, transition_event
from .telemetry import FrameRing, TelemetryFile
from .watch import Watchdog

__all__ = ["RuntimeConfig", "SessionProcess", "Supervisor", "main"]

log = logging.getLogger("exorehab.runtime")

N = 7
DECIMATE = 10  # 1 kHz → 100 Hz in the file and the stream
STATUS_EVERY_S = 0.1  # status events to clients between transitions
WEB_BUSY_GRACE = 5.0
"""A silent dashboard server that is still computing (its CPU time grew within the last
``web_timeout_s``) gets this many times ``web_timeout_s`` before the protective stop
(:meth:`Supervisor.check_web`)."""
FRAMES_EVERY_S = 1 / 30
ESTOP_CONFIRM_S = 5.0
"""How long an e-stop's answer waits for the control process to report the latch
(:meth:`Supervisor._estop`); the torque is off whether or not it waited."""
OBSERVER_OPS = ("sessions", "journal", "leases")  # an observer reads; it never acts


@dataclass(frozen=True)
class RuntimeConfig:
    """What the web side starts the runtime with (JSON on its stdin)."""

    address: str  # unix:/path of the client socket
    key: str  # clients must present it in their hello
    data_dir: str
    secret: str = ""  # the token key: the e-stop listener checks tokens with it
    estop_host: str = "127.0.0.1"
    estop_port: int = 0  # 0: a free port
    allowed_origins: tuple[str, ...] = ()  # browser origins that may post STOP (CORS)
    web_timeout_s: float = 2.0
    parent_pid: int | None = None  # exit (after a protective stop) when it is gone
    journal_floor: int = 0  # the highest journal seq the web side has stored
    max_realtime: int = 0  # real-time sessions live at once (0: no cap; app.runtime.cpu)


def process_cpu_seconds(pid: int | None) -> float | None:
    """User + system CPU time of process ``pid`` [s] from ``/proc`` (None if unknown)."""
    if pid is None:
        return None
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


class RuntimeError_(Exception):
    """A request the runtime refuses: ``code`` (protocol.CODES), words, and ``facts``
    (the refusal's parts, for whoever words it in another language)."""

    def __init__(self, code: str, message: str, **facts: Any) -> None:
        super().__init__(message)
        self.code = code
        self.facts = facts


def _took_effect(proc: Any, state: str | None = None) -> dict[str, Any]:
    """An action's answer: the state it took effect in (``proc.state`` unless given),
    with the latch and the fault (and its reason, ``app.reasons``) of the same status.
    The web side's copy of the status may lag the answer (its status event can follow
    it), so the answer carries them all (``app.server.routers.sessions._answered``)."""
    st = proc.status
    return {
        "state": proc.state if state is None else state,
        "latched": bool(st.get("latched")),
        "fault": st.get("fault"),
        "fault_reason": st.get("fault_reason"),
    }


def _illegal(action: str, state: str) -> RuntimeError_:
    allowed = list(ACTIONS[action])
    return RuntimeError_(
        "illegal",
        f"cannot {action} a session that is {state}; {action} is allowed when "
        f"{' or '.join(allowed)}",
        action=action,
        state=state,
        allowed=allowed,
    )


class SessionProcess:
    """One session's control process, its heartbeat and its telemetry."""

    def __init__(self, sup: Supervisor, spec: SessionSpec, target: str) -> None:
        self.sup, self.spec, self.id, self.target = sup, spec, spec.session_id, target
        self.ring = FrameRing(N)
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(
            target=control_process,
            args=(child, spec, self.ring.name, N),
            name=f"exorehab-session-{self.id}",
            daemon=True,
        )
        self.file = TelemetryFile(sup.telemetry_path(self.id), N, 1e-3, DECIMATE)
        self.status: dict[str, Any] = {"state": "idle"}
        self.state = "idle"
        self.error: str | None = None
        self.frames: deque[tuple[int, list[float]]] = deque(maxlen=600)  # 6 s at 100 Hz
        self._frame_no = 0
        self._decim = 0
        self._unsent: list[list[float]] = []
        self._unsent_first = 0
        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self.lock = threading.RLock()  # serialises actions on this session
        self.pending: dict[str, Any] = {}  # who asked for the transition under way
        self.ended = False
        self.end_recorded = threading.Event()  # set with ``ended``: its last status is in
        self.proc.start()
        child.close()
        self.thread = threading.Thread(target=self._supervise, name=f"sup-{self.id}", daemon=True)
        self.thread.start()
        self.beat = threading.Thread(target=self._beat, name=f"hb-{self.id}", daemon=True)
        self.beat.start()

    @property
    def alive(self) -> bool:
        return self.proc.is_alive()

    def send(self, cmd: str, **kw: Any) -> None:
        with self._send_lock:
            self.conn.send({"cmd": cmd, **kw})

    def wait_for(self, states: tuple[str, ...], timeout: float) -> str:
        self.wait_until(lambda: self.state in states, timeout)
        return self.state

    def wait_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Wait (bounded) until ``done()`` holds after a message, the process fails or
        ends; whether it held."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not done() and self.error is None and self.proc.is_alive():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._changed.wait(min(left, 0.1))
            return done()

    # ---------------------------------------------------------------- threads
    def _beat(self) -> None:
        while not self._stop.is_set() and self.proc.is_alive():
            with contextlib.suppress(OSError, BrokenPipeError, ValueError):
                self.send("hb")
            self._stop.wait(0.1)

    def _supervise(self) -> None:
        last_flush = last_frames = 0.0
        last_sync = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                self._drain()
                self._pump_frames()
                if now - last_frames >= FRAMES_EVERY_S:
                    self._publish_frames()
                    last_frames = now
                if now - last_flush >= 0.5:
                    sync = now - last_sync >= 5.0
                    self.file.flush(sync=sync)
                    last_flush = now
                    if sync:
                        last_sync = now
                if not self.proc.is_alive():
                    self._drain()
                    self._pump_frames()
                    self._publish_frames()
                    if self.state in LIVE and self.error is None:
                        self._on_message(
                            {
                                "type": "status",
                                **self.status,
                                "state": "faulted",
                                "fault": "the control process ended unexpectedly",
                            }
                        )
                    break
                time.sleep(0.01)
        finally:
            self.file.close()
            self.ended = True
            self.end_recorded.set()
            with self._changed:
                self._changed.notify_all()
            self.sup.on_ended(self)

    def _drain(self) -> None:
        with contextlib.suppress(EOFError, OSError):
            while self.conn.poll():
                self._on_message(self.conn.recv())

    def _pump_frames(self) -> None:
        frames = self.ring.read_new()
        if frames.size == 0:
            return
        self.file.append(frames)
        for row in frames:
            if self._decim % DECIMATE == 0:
                values = row.tolist()
                self.frames.append((self._frame_no, values))
                if not self._unsent:
                    self._unsent_first = self._frame_no
                self._unsent.append(values)
                self._frame_no += 1
            self._decim += 1

    def _publish_frames(self) -> None:
        if self._unsent:
            rows, self._unsent = self._unsent, []
            self.sup.broadcast(
                {"ev": "frames", "session": self.id, "first": self._unsent_first, "rows": rows}
            )

    def _on_message(self, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        if kind == "error":
            self.error = msg["message"]
            old = self.state
            self.state = "faulted"
            self.status = {**self.status, "state": "faulted", "fault": f"could not start: {msg}"}
            self.sup.on_status(self, old, self.state)
        elif kind == "status":
            old = self.state
            self.status = msg
            self.state = msg["state"]
            self.sup.on_status(self, old, self.state)
        with self._changed:
            self._changed.notify_all()

    def close(self, timeout: float = 3.0) -> None:
        """Torque off and end the process."""
        with contextlib.suppress(Exception):
            if self.proc.is_alive():
                if self.state in ("running", "paused"):  # moving: that is an e-stop
                    self.pending = {"action": "estop", "who": "runtime shutdown"}
                    self.send("estop", who="runtime shutdown")
                self.send("shutdown")  # torque off (braked already otherwise), exit
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        self._stop.set()
        if threading.current_thread() is not self.thread:
            self.thread.join(timeout)
        self.beat.join(timeout)
        self.ring.close()


class Client:
    """One connected client: a reader thread, and a sender that never blocks the runtime."""

    def __init__(self, sup: Supervisor, sock: socket.socket) -> None:
        self.sup, self.sock = sup, sock
        self.role = "observer"
        self.out: queue.Queue[bytes] = queue.Queue(maxsize=2000)
        self.closed = threading.Event()
        self.watchdog: Watchdog | None = None
        threading.Thread(target=self._read, name="rt-client-read", daemon=True).start()
        threading.Thread(target=self._write, name="rt-client-write", daemon=True).start()

    def push(self, msg: dict[str, Any], must: bool = False) -> None:
        """Queue a message; drop it if the client does not keep up (unless ``must``)."""
        data = encode(msg)
        try:
            self.out.put_nowait(data)
        except queue.Full:
            if must:  # an answer: make room by dropping the oldest event
                with contextlib.suppress(queue.Empty):
                    self.out.get_nowait()
                with contextlib.suppress(queue.Full):
                    self.out.put_nowait(data)

    def _write(self) -> None:
        while not self.closed.is_set():
            try:
                data = self.out.get(timeout=0.5)
            except queue.Empty:
                continue
            try:
                self.sock.sendall(data)
            except OSError:
                self.close()

    def _read(self) -> None:
        reader = LineReader(self.sock)
        try:
            hello = reader.read()
            if (
                hello is None
                or hello.get("op") != "hello"
                or hello.get("v") != VERSION
                or hello.get("key") != self.sup.config.key
            ):
                self.close()
                return
            self.role = "web" if hello.get("role") == "web" else "observer"
            self.push(
                {
                    "re": 0,
                    "ok": True,
                    "v": VERSION,
                    "pid": os.getpid(),
                    "estop_port": self.sup.estop_port,
                },
                must=True,
            )
            if self.role == "web":
                self.watchdog = self.sup.web_connected(self)
            else:
                self.sup.observer_connected(self)
            while not self.closed.is_set():
                msg = reader.read()
                if msg is None:
                    break
                if self.watchdog is not None:
                    self.watchdog.feed()
                if msg.get("op") == "hb":
                    continue
                if self.role != "web" and msg.get("op") not in OBSERVER_OPS:
                    self.push(
                        {
                            "re": msg.get("id"),
                            "ok": False,
                            "code": "forbidden",
                            "error": f"an observer may only read ({', '.join(OBSERVER_OPS)})",
                        },
                        must=True,
                    )
                    continue
                threading.Thread(
                    target=self._answer, args=(msg,), name="rt-request", daemon=True
                ).start()
        except (OSError, ProtocolError) as exc:
            log.warning("runtime client dropped: %s", exc)
        finally:
            self.close()

    def _answer(self, msg: dict[str, Any]) -> None:
        rid = msg.get("id")
        try:
            out = self.sup.request(msg)
            reply = {"re": rid, "ok": True, **out}
        except RuntimeError_ as exc:
            reply = {"re": rid, "ok": False, "code": exc.code, "error": str(exc)}
            if exc.facts:
                reply["facts"] = exc.facts
        except Exception as exc:  # never leave a request unanswered
            log.exception("runtime request failed")
            reply = {"re": rid, "ok": False, "code": "unavailable", "error": repr(exc)}
        self.push(reply, must=True)

    def close(self) -> None:
        if self.closed.is_set():
            return
        self.closed.set()
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()
        if self.watchdog is not None:
            self.watchdog.close()
        self.sup.client_gone(self)


class Supervisor:
    """The runtime (see the module docstring). ``now`` is injected for tests."""

    def __init__(
        self,
        config: RuntimeConfig,
        now: Any = time.monotonic,
        web_cpu: Callable[[], float | None] | None = None,
    ) -> None:
        self.config, self.now = config, now
        # the dashboard server's CPU time [s] (None: unknown), for check_web
        self.web_cpu = web_cpu or (lambda: process_cpu_seconds(config.parent_pid))
        self._web_cpu_seen: float | None = None
        self._web_cpu_moved_at = -math.inf
        self.data_dir = Path(config.data_dir)
        self.sessions: dict[int, SessionProcess] = {}
        self.leases = Leases()
        self.journal = Journal(
            self.data_dir / "runtime" / "journal.jsonl", floor=config.journal_floor
        )
        self.clients: set[Client] = set()
        self._lock = threading.Lock()
        self._locks: dict[int, threading.RLock] = {}
        self._admitting: set[int] = set()  # real-time sessions admitted, process starting
        self._limits_seq = 0  # numbers each live-limits request (the worker echoes it)
        self._assistance_seq = 0  # numbers each live assistance change (echoed too)
        self._web: Watchdog | None = None
        self._web_lost_reported = False
        self._last_status: dict[int, float] = {}
        self.estop_port = 0
        self.stopping = threading.Event()

    # ---------------------------------------------------------------- clients
    def web_connected(self, client: Client) -> Watchdog:
        with self._lock:
            self._web = Watchdog(self.config.web_timeout_s, self.now)
            self._web_lost_reported = False
            self.clients.add(client)
        return self._web

    def observer_connected(self, client: Client) -> None:
        """An observer (the 3D viewer process): sent every event like the web client,
        never watched: its silence, stalls or leaving stop nothing."""
        with self._lock:
            self.clients.add(client)

    def client_gone(self, client: Client) -> None:
        with self._lock:
            self.clients.discard(client)

    def broadcast(self, msg: dict[str, Any], must: bool = False) -> None:
        for c in list(self.clients):
            c.push(msg, must=must)

    def check_web(self) -> str | None:
        """Once per tick of the watch thread: a protective stop when the web side is
        gone or silent past ``web_timeout_s`` (returns the reason when it acts).

        *Gone*: its connection closed (crashed, killed): at once. *Silent*: no line from
        it for ``web_timeout_s`` while its process used no CPU for as long (stopped,
        deadlocked, hung in the kernel). A silent server whose CPU time still grows is
        busy, not gone — under a CPU-bound flood on 2 cores its heartbeat thread waited
        more than 2 s for the interpreter lock while it served (the soak bench): it gets
        ``WEB_BUSY_GRACE`` × ``web_timeout_s`` before the stop. Where the CPU time cannot
        be read (no /proc, no parent pid) silence alone counts, as before."""
        now = self.now()
        cpu = self.web_cpu()
        if cpu is not None and cpu != self._web_cpu_seen:
            self._web_cpu_seen, self._web_cpu_moved_at = cpu, now
        web = self._web
        if web is None or not web.expired or self._web_lost_reported:
            return None
        silent = web.silent_for()
        computing = cpu is not None and now - self._web_cpu_moved_at < web.timeout
        if not web.closed and computing and silent <= WEB_BUSY_GRACE * web.timeout:
            return None
        self._web_lost_reported = True
        if web.closed:
            why = Reason(
                N_("the dashboard server disconnected from the control runtime: protective stop")
            )
        elif computing:
            why = Reason(
                N_("the dashboard server did not answer for {s} s (busy): protective stop"),
                {"s": round(silent, 1)},
            )
        else:
            why = Reason(
                N_("the dashboard server did not answer for {s} s: protective stop"),
                {"s": round(silent, 1)},
            )
        self.protective_stop_all(why)
        return why.english()

    def protective_stop_all(self, reason: Reason) -> None:
        """A protective stop of every moving session, ``reason`` its words (the control
        process writes it into its fault, template and values: ``app.reasons``)."""
        for proc in list(self.sessions.values()):
            if proc.alive and proc.state in ("running", "paused"):
                with contextlib.suppress(Exception):
                    proc.pending = {"action": "fault", "who": None, "via": "runtime"}
                    proc.send("protective_stop", reason=reason.as_dict())

    # ---------------------------------------------------------------- callbacks
    def telemetry_path(self, session_id: int) -> Path:
        return self.data_dir / "telemetry" / f"session-{session_id}"

    def on_status(self, proc: SessionProcess, old: str, new: str) -> None:
        st = proc.status
        now = time.monotonic()
        if old != new:
            ev = transition_event(old, new, bool(st.get("latched")), proc.pending.get("action"))
            if ev is not None:
                pend = proc.pending if proc.pending.get("action") in (ev, None, "fault") else {}
                entry = self.journal.append(
                    proc.id,
                    ev,
                    new,
                    old,
                    reason=st.get("fault")
                    if ev in ("fault", "estop")
                    else st.get("end_reason")  # a complete that ran out of time says so
                    if ev == "complete"
                    else None,
                    who=pend.get("who"),
                    user_id=pend.get("user_id"),
                    via=pend.get("via"),
                    session_t=st.get("t"),
                )
                proc.pending = {}
                self.broadcast({"ev": "journal", "entry": entry}, must=True)
            self.broadcast({"ev": "status", "session": proc.id, "status": st}, must=True)
            self._last_status[proc.id] = now
        elif now - self._last_status.get(proc.id, 0.0) >= STATUS_EVERY_S:
            self._last_status[proc.id] = now
            self.broadcast({"ev": "status", "session": proc.id, "status": st})

    def on_ended(self, proc: SessionProcess) -> None:
        self.leases.release(proc.target, proc.id)
        status = {**proc.status, "live": False, "exit_code": proc.proc.exitcode}
        self.broadcast({"ev": "ended", "session": proc.id, "status": status}, must=True)

    # ---------------------------------------------------------------- requests
    def request(self, msg: dict[str, Any]) -> dict[str, Any]:
        op = msg.get("op")
        if op == "launch":
            return self.launch(
                spec_from_dict(msg["spec"]),
                str(msg.get("action", "start")),
                msg.get("from_state"),
                who=msg.get("who"),
                user_id=msg.get("user_id"),
            )
        if op == "command":
            return self.command(
                int(msg["session"]),
                str(msg["action"]),
                who=msg.get("who"),
                user_id=msg.get("user_id"),
                via=msg.get("via", "dashboard"),
            )
        if op == "limits":
            return self.limits(int(msg["session"]), msg.get("lower_deg"), msg.get("upper_deg"))
        if op == "assistance":
            return self.assistance(
                int(msg["session"]), msg.get("level"), msg.get("who"), msg.get("user_id")
            )
        if op == "sessions":
            return {
                "sessions": {
                    str(i): {**p.status, "live": p.alive, "pid": p.proc.pid}
                    for i, p in list(self.sessions.items())
                }
            }
        if op == "journal":
            return {"entries": self.journal.since(int(msg.get("after", 0)))}
        if op == "leases":
            return {"leases": self.leases.snapshot()}
        raise RuntimeError_("bad_request", f"unknown operation {op!r}")

    def _session_lock(self, session_id: int) -> threading.RLock:
        with self._lock:
            return self._locks.setdefault(session_id, threading.RLock())

    def live(self, session_id: int) -> SessionProcess | None:
        proc = self.sessions.get(session_id)
        return proc if proc is not None and proc.alive and not proc.ended else None

    def launch(
        self,
        spec: SessionSpec,
        action: str,
        from_state: str | None,
        who: str | None = None,
        user_id: int | None = None,
        timeout: float = 90.0,
    ) -> dict[str, Any]:
        """Start ``spec``'s control process (lease first), then ``action`` on it."""
        if action not in ("start", "rearm"):
            raise RuntimeError_("bad_request", f"launch is for start or rearm, not {action!r}")
        sid = spec.session_id
        with self._session_lock(sid):
            proc = self.live(sid)
            if proc is not None:  # a concurrent request got here first: one process
                return self.command(sid, action, who=who, user_id=user_id)
            target = normalise_target(sid, spec.plant)
            self._admit(spec)
            try:
                self.leases.take(target, sid)
            except LeaseHeld as exc:
                holder = self.live(exc.holder)
                state = holder.state if holder is not None else "ending"
                raise RuntimeError_(
                    "conflict",
                    f"the robot at {target} is in use by session {exc.holder} ({state}); "
                    "stop that session first",
                    target=target,
                    holder=exc.holder,
                    state=state,
                ) from None
            try:
                old = self.sessions.pop(sid, None)
                if old is not None:
                    old.close()
                proc = SessionProcess(self, spec, target)
                proc.pending = {"action": "rearm", "who": who, "user_id": user_id}
                self.sessions[sid] = proc
                state = proc.wait_for(("armed", "faulted"), timeout)
                if state != "armed":
                    why = proc.error or f"the control process did not arm (state {state})"
                    proc.close()
                    self.sessions.pop(sid, None)
                    raise RuntimeError_("unavailable", why)
            except RuntimeError_:
                self.leases.release(target, sid)
                raise
            except Exception as exc:
                self.leases.release(target, sid)
                raise RuntimeError_("unavailable", f"{type(exc).__name__}: {exc}") from None
            finally:
                with self._lock:
                    self._admitting.discard(sid)
            if action == "rearm" and from_state is not None:
                entry = self.journal.append(
                    sid, "rearm", "armed", from_state, who=who, user_id=user_id, via="dashboard"
                )
                self.broadcast({"ev": "journal", "entry": entry}, must=True)
            if action == "start":
                return self.command(sid, "start", who=who, user_id=user_id)
            return _took_effect(proc)

    def _admit(self, spec: SessionSpec) -> None:
        """Refuse a real-time session beyond ``config.max_realtime`` live at once.

        Each 1 kHz loop on the simulated arm takes about half a CPU here
        (``app.runtime.cpu.RT_SESSION_CPU``). At SCHED_FIFO, loops asking for more CPU
        than the machine has starve everything below them, this process's heartbeat
        and e-stop threads included: the soak bench's 5 sessions on 2 CPUs lost three
        sessions at once to "heartbeat lost". So a session that would pass the cap is
        refused before its process starts, saying how many run and why."""
        cap = self.config.max_realtime
        if spec.clock != "realtime" or cap <= 0:
            return
        with self._lock:
            busy = {
                sid
                for sid, p in self.sessions.items()
                if p.spec.clock == "realtime" and p.alive and not p.ended and p.state in LIVE
            } | self._admitting
            busy.discard(spec.session_id)
            if len(busy) >= cap:
                ids = ", ".join(map(str, sorted(busy)))
                plural = "s" if len(busy) != 1 else ""
                raise RuntimeError_(
                    "unavailable",
                    f"this control computer already runs {len(busy)} real-time session"
                    f"{plural} (sessions {ids}), as many as it can at once "
                    f"(EXOREHAB_MAX_REALTIME_SESSIONS={cap}): stop one first",
                )
            self._admitting.add(spec.session_id)

    def command(
        self,
        session_id: int,
        action: str,
        who: str | None = None,
        user_id: int | None = None,
        via: str | None = "dashboard",
        timeout: float = 12.0,  # a bound (the client waits 15 s): a loaded CI run took > 5
    ) -> dict[str, Any]:
        """``action`` on a live session, serialised and idempotent; returns its state."""
        if action not in ACTIONS:
            raise RuntimeError_("bad_request", f"unknown action {action!r}")
        lock = self._session_lock(session_id)
        if action == "estop":
            return self._estop(session_id, who, user_id, via)  # never waits for the lock
        with lock:
            proc = self.live(session_id)
            if proc is None:
                ended = self.sessions.get(session_id)
                if ended is not None:
                    ended.end_recorded.wait(1.0)  # (bounded) it is recording its end
                if ended is not None and ended.ended and ended.state not in ACTIONS[action]:
                    # its process ended just now (completed, say), which the web side
                    # hears a moment later: refused for that state, not "unavailable"
                    # (the stateful API run found a 503 for a stop just after the end)
                    raise _illegal(action, ended.state)
                raise RuntimeError_("ended", "the session has no live control process")
            state = proc.state
            if state in EXPECT[action] and action != "rearm":
                return _took_effect(proc, state)
            if state not in ACTIONS[action]:
                raise _illegal(action, state)
            if action == "rearm":  # braked → armed: it runs its loop again
                self._admit(proc.spec)
            try:
                proc.pending = {"action": action, "who": who, "user_id": user_id, "via": via}
                proc.send(action, who=who or "operator")
                state = proc.wait_for(EXPECT[action], timeout)
            finally:
                with self._lock:
                    self._admitting.discard(session_id)
            return _took_effect(proc, state)

    def limits(
        self, session_id: int, lower_deg: Any, upper_deg: Any, timeout: float = 12.0
    ) -> dict[str, Any]:
        """Narrow a live session's position limits (a range of motion edited while it
        runs; ``app.safety.Safety.tighten``: only the narrowing applies). Not behind the
        session's action lock: it must not wait for a start or stop under way. Answers
        the limits the control process now checks and its state."""
        bounds = [_joint_degrees(lower_deg, "lower_deg"), _joint_degrees(upper_deg, "upper_deg")]
        proc = self.live(session_id)
        if proc is None:  # nothing drives the arm: the next session reads the new range
            raise RuntimeError_("ended", "the session has no live control process")
        with self._lock:
            self._limits_seq += 1
            seq = self._limits_seq
        proc.send("limits", lower_deg=bounds[0], upper_deg=bounds[1], seq=seq)
        if not proc.wait_until(lambda: _limits_seq(proc.status) >= seq, timeout):
            if proc.ended or not proc.alive:  # it ended (braked linger) before taking them
                raise RuntimeError_("ended", "the session's control process ended")
            raise RuntimeError_("unavailable", "the control process did not confirm the new limits")
        applied = proc.status["limits"]
        return {
            "state": proc.state,
            "lower_deg": applied["lower_deg"],
            "upper_deg": applied["upper_deg"],
        }

    def assistance(
        self,
        session_id: int,
        level: Any,
        who: str | None = None,
        user_id: int | None = None,
        timeout: float = 12.0,
    ) -> dict[str, Any]:
        """An assistive session's assistance level, changed live: sent to its control
        process, confirmed (the status echoes the request's number), journalled. Not
        behind the session's action lock, like :meth:`limits`."""
        if isinstance(level, bool) or not isinstance(level, int | float):
            raise RuntimeError_("bad_request", "level: a number from 0 to 1")
        if not (math.isfinite(level) and 0.0 <= level <= 1.0):
            raise RuntimeError_("bad_request", f"level {level!r} is outside 0 to 1")
        proc = self.live(session_id)
        if proc is None:
            raise RuntimeError_("ended", "the session has no live control process")
        if proc.spec.mode != "assistive":
            raise RuntimeError_(
                "illegal",
                f"session {session_id} is {proc.spec.mode}: only an assistive "
                "session has an assistance level",
            )
        if proc.state not in LIVE:
            raise RuntimeError_(
                "illegal", f"cannot change the assistance of a session that is {proc.state}"
            )
        old = (proc.status.get("assistance") or {}).get("level")
        with self._lock:
            self._assistance_seq += 1
            seq = self._assistance_seq
        proc.send("assistance", level=float(level), seq=seq)

        def echoed() -> bool:
            return int((proc.status.get("assistance") or {}).get("seq", 0)) >= seq

        if not proc.wait_until(echoed, timeout):
            if proc.ended or not proc.alive:
                raise RuntimeError_("ended", "the session's control process ended")
            raise RuntimeError_("unavailable", "the control process did not confirm the level")
        now = float(proc.status["assistance"]["level"])
        was = "?" if old is None else f"{100 * float(old):.0f} %"
        entry = self.journal.append(
            session_id,
            "assistance",
            proc.state,
            None,
            reason=f"{was} → {100 * now:.0f} %",
            who=who,
            user_id=user_id,
            via="dashboard",
            session_t=proc.status.get("t"),
        )
        self.broadcast({"ev": "journal", "entry": entry}, must=True)
        return {"state": proc.state, "level": now, "from": old}

    def _estop(
        self, session_id: int, who: str | None, user_id: int | None, via: str | None
    ) -> dict[str, Any]:
        proc = self.live(session_id)
        if proc is None:
            return {"state": None, "latched": False, "live": False}
        if not proc.status.get("latched"):
            proc.pending = {"action": "estop", "who": who, "user_id": user_id, "via": via}
        try:
            proc.send("estop", who=who or "operator")
        except (OSError, EOFError):
            # its control process ended just now (the pipe is closed): it drives no
            # torque any more, which is what the stop asks; the watch records its end.
            # Found by the stateful API run (a 503 "could not estop: BrokenPipeError").
            return {**_took_effect(proc), "live": False}
        # the control process latches and publishes in the period after the command;
        # on a loaded host that can take longer than a second (a loaded CI run saw it),
        # so the answer waits (bounded) for the latch itself, not for a fixed second.
        # Torque is off at the control process whether or not the answer waited.
        latched = proc.wait_until(lambda: bool(proc.status.get("latched")), ESTOP_CONFIRM_S)
        return {**_took_effect(proc), "latched": latched, "live": True}

    # ---------------------------------------------------------------- life
    def serve(self, ready_out: TextIO | None = None) -> None:
        """Accept clients, run the e-stop listener and the watch thread, until stopped;
        the ready line goes to ``ready_out`` (the parent's pipe: ``child.read_config``)."""
        from .estop import EstopListener

        server = listen(self.config.address)
        listener = EstopListener(self, self.config)
        self.estop_port = listener.port
        threading.Thread(target=listener.serve_forever, name="estop", daemon=True).start()
        threading.Thread(target=self._watch, name="rt-watch", daemon=True).start()
        ready = {"ready": True, "pid": os.getpid(), "estop_port": self.estop_port}
        out = ready_out or sys.stdout
        out.write(json.dumps(ready) + "\n")  # the parent waits for this line
        out.flush()
        server.settimeout(0.2)
        try:
            while not self.stopping.is_set():
                try:
                    sock, _ = server.accept()
                except TimeoutError:
                    continue
                except OSError:
                    break
                sock.settimeout(None)
                Client(self, sock)
        finally:
            server.close()
            listener.shutdown()
            self.shutdown()

    def _watch(self) -> None:
        parent = self.config.parent_pid
        while not self.stopping.is_set():
            self.check_web()
            if parent is not None and not pid_alive(parent):
                self.protective_stop_all(
                    Reason(
                        N_(
                            "the dashboard server ended while the session was moving: "
                            "protective stop"
                        )
                    )
                )
                self._wait_braked(3.0)
                self.stopping.set()
                return
            time.sleep(0.05)

    def _wait_braked(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        for proc in list(self.sessions.values()):
            proc.wait_for(("faulted", "stopped", "completed"), max(0.0, end - time.monotonic()))

    def shutdown(self) -> None:
        self.stopping.set()
        for proc in list(self.sessions.values()):
            proc.close()
        self.sessions.clear()
        self.journal.close()


def _joint_degrees(value: Any, name: str) -> list[float]:
    """``N`` finite numbers [°] (a malformed request never reaches a control process)."""
    if not isinstance(value, list) or len(value) != N:
        raise RuntimeError_("bad_request", f"{name}: {N} numbers in degrees")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise RuntimeError_("bad_request", f"{name}: {N} finite numbers in degrees")
        out.append(float(v))
    return out


def _limits_seq(status: dict[str, Any]) -> int:
    return int((status.get("limits") or {}).get("seq", 0))


RUNTIME_NICE = -10


def _outrank_the_web() -> None:
    """Run this process (every thread it starts, and the control processes it spawns,
    which then ask for SCHED_FIFO) at nice -10: on a machine the web process saturates,
    the heartbeat to the control processes and the e-stop listener must not wait behind
    it (the soak bench, 5 sessions under a flood: one session lost its 0.5 s heartbeat
    with the supervisor at nice 0 while the bare-loop baseline saw no stall that long).
    Needs CAP_SYS_NICE or an RLIMIT_NICE ≥ 30 (compose: ``ulimits: nice``); without, the
    runtime runs at the web's priority and says so. Called before any thread starts:
    Linux's nice value is per thread, inherited at creation."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, RUNTIME_NICE)
    except OSError as exc:
        log.warning("the runtime could not raise its priority (%s): it runs at the web's", exc)


def main() -> int:
    """``python -m app.runtime.supervisor``: read the config (JSON) from stdin, serve."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s runtime %(message)s")
    _outrank_the_web()
    raw, ready_out = read_config()
    raw["allowed_origins"] = tuple(raw.get("allowed_origins") or ())
    config = RuntimeConfig(**raw)
    sup = Supervisor(config)
    signal.signal(signal.SIGTERM, lambda *_: sup.stopping.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the web side, which stops us
    sup.serve(ready_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
