"""``exorehab bench --only soak``: K real-time sessions under abuse, one e-stop each.

A real ``exorehab serve`` on 127.0.0.1 (its own data directory, a free port) runs
``K`` passive real-time sessions on the simulated plant (7-DoF ``rbf-ftsmc-pp``, elbow
flexion) **at the same time**, each for ``seconds`` of wall time from its first start
(default 5 × 60 s), while the server is abused. Everything is bounded in count and in
time, and goes to 127.0.0.1 only.

Settings (environment; :func:`bench_soak`'s arguments win):

==============================  =======  ============================================
``EXOREHAB_SOAK_SESSIONS``      auto     K, concurrent sessions: 5, or fewer where the
                                         runtime runs fewer real-time sessions at once
                                         (``app.runtime.cpu.realtime_capacity``: 2 on
                                         2 CPUs; more are refused, and reported)
``EXOREHAB_SOAK_SECONDS``       60       each session's length [s, wall time]
``EXOREHAB_SOAK_STREAMS``       200      live WebSocket streams in all
``EXOREHAB_SOAK_REST_PER_S``    50       REST requests a second (besides the monitor)
``EXOREHAB_SOAK_BODY_MB``       10       the unauthenticated body [MB = 10**6 bytes]
``EXOREHAB_SOAK_BODY_EVERY_S``  5        how often it is sent [s]
``EXOREHAB_SOAK_SEED``          random   the seed of the e-stop times (reported)
``EXOREHAB_SOAK_BASELINE``      one      ``one`` bare loop, or ``per-cpu``: one pinned
                                         to each CPU the bench may use
==============================  =======  ============================================

**The abuse** (server-wide, for the whole run, so every session runs under all of it;
in two child processes, so that this process, which presses STOP and takes the
times, stays idle):

- ``streams``: ``EXOREHAB_SOAK_STREAMS`` WebSocket streams
  (``WS /api/v1/sessions/{id}/stream?token=…``), spread round-robin over the K
  sessions, each read to the end (a closed one reconnects, at most 3 times). The
  stream caps (``EXOREHAB_MAX_STREAMS_PER_USER``/``EXOREHAB_MAX_STREAMS``, 8/64 by
  default) are **raised in the bench server's environment** to streams + 16: the
  stream endpoint admits only the session's owner (or an admin), so spreading the
  streams over several users would need several owners; the caps themselves are
  tested in ``tests/server/test_limits.py``.
- ``web``: ``EXOREHAB_SOAK_REST_PER_S`` REST requests a second, open loop (request
  ``k`` is due at ``k / rate``, at most 64 in flight, the rest shed and counted: a
  slow server still gets the offered rate; a mix of ``GET /sessions/{id}``,
  ``/sessions/{id}/events``, ``/sessions``, ``/healthz``); a 10 MB body to
  ``POST /api/v1/sessions`` **without a token** every 5 s, alternately with a
  ``Content-Length`` and chunked (413 expected; the status codes are counted, ``reset``
  when the server closed before its answer could be read, with the bytes this side
  had sent when it saw the answer); one 3D viewer (the owner's
  ``POST /sessions/{id}/view-token``, then a real WebSocket client on
  ``WS /sessions/{id}/viser?token=…``, at the answer's ``viewer_url`` where the server
  gives the 3D view its own origin, with the ``viser-v<version>`` subprotocol, reading
  every frame, reconnecting as viser's client does, at most 5 times); and a second
  therapist opening exercise 3D views up to the per-user cap
  (``EXOREHAB_MAX_VIEWS_PER_USER``, passed on to the server; 4 by default), each up
  before the next, kept open and read, then asking for one more (``past_cap``: its
  view token should be refused with 429, or else its socket with 4429).
- **One e-stop per session** at a random time (uniform in 20–70 % of its length,
  seeded): ``POST <estop_url>`` (the runtime's own listener) with the body
  ``{"token": <login token>}`` as ``text/plain`` on a fresh connection; then
  ``rearm`` and ``start`` (the plan starts again), and the session goes on to its end,
  where the bench stops it (``stop``: a 0.5 s hold, then torque off). A session that
  faults by itself is re-armed and started again too (at most 3 times). A session's
  length and its e-stop time count from its first start as the runtime journals it:
  under the flood the web server may take tens of seconds to answer the start request
  (the session runs meanwhile), so the bench watches the runtime's journal, not the
  web server, to know when to press (:class:`_Soak`); ``per_session[].actions`` logs
  every action with its time from the soak's start and how long the server took.

**e-stop latency** (``estop_ms``: request → torque off *in telemetry*). ``t_send`` is
this process's wall clock just before the request is written. The control process
turns torque off when it handles the command and its next 1 kHz frame is the first
braked one (state ``stopped``, τ = 0) at session time ``session_t``: the value the
runtime journals with the ``estop`` event, stamped ``ts`` (unix s) by the runtime when
it reads the control process's ``stopped`` status (the same entry is the timeline's
event, ``GET /sessions/{id}/events``: ``at``, ``session_t``; the bench reads the
journal file of its own data directory for the exact ``ts``). The session clock is put
on the wall clock at that one point: the first 100 Hz telemetry row
(``GET /sessions/{id}/telemetry?format=csv``) at or after ``session_t`` with state
``stopped`` and every τ zero, at session time ``t_row``, happened at
``ts + (t_row − session_t)``, and ``estop_ms = ts + (t_row − session_t) − t_send``. It
is an upper bound: ``ts`` comes after the torque off by the pipe and the runtime's
≤ 10 ms read loop, and ``t_row`` is up to 9 ms after the first braked frame (the file
keeps every 10th frame). Per stop the split is also given (``estop_split_ms``):
``receipt`` (the listener's ``received_unix_ms`` − ``t_send``: one host, one clock) and
``answer`` (request → the listener's answer, which it gives once the control process
has reported torque off). p50/p99/max are over all stops (nearest rank: with 5 stops
p99 is the max).

**Loop figures** (``loop``): each run of a session (start → e-stop, re-arm → stop, …)
has its own ``app.runner.LoopStats``; the bench reads each run's ``loop_health`` once
the run has ended (its final figures). ``lateness_p99_us`` is the largest run p99 (an
upper bound of the pooled p99), ``lateness_max_us`` the worst cycle of all,
``missed_per_s`` all missed periods over all run time (cycles + missed periods, at
1 ms each), ``own_cost_us`` the largest run p99 of the loop's own work per period.

**Host baseline** (``host_baseline``): a bare 1 kHz loop in its own process, run
from before the first start to after the last stop: no work, the pacing of
``app.runner.RealtimeClock`` (sleep, then spin the last 0.2 ms), ``SCHED_FIFO`` and no
cyclic GC when allowed (``plant.link.realtime_priority``, as the control processes
get), the control processes' CPU setting (``EXOREHAB_RT_CPU``: unpinned by default).
Each cycle's lateness is counted as the loop counts it (``ControlLoop._pace``: against
its own deadline, an overrun's missed periods counted); every cycle ≥ 0.5 ms late is
kept with its wall time (``stalls``, at most 50,000). ``bare_loop_max_us`` is its
worst cycle; ``timeline`` lists its 20 worst stalls (``[t_s, late_us]``, ``t_s`` from
the soak's start, as the faults' ``t_s``).

**The cause rule** (``faults[].cause``):

- ``injected``: the bench's own e-stops (an ``estop`` event matched to a press).
- ``host``: a fault whose reason names a size — ``stalled for X ms``, ``missed N
  periods within one second``, ``heartbeat lost`` (the 0.5 s heartbeat timeout),
  ``did not answer for X s`` — where the bare loop, in the window from 2 s before to
  0.25 s after the fault event's time (the event comes after the 0.3 s hold), had a
  stall of at least 80 % of that size (for a count: at least 80 % of N missed
  periods within one second). That is, the same host, doing nothing, was held up as
  long at that time. (A host stall may hit one CPU only: with the default single,
  unpinned baseline a host stall on the other CPU goes unseen, so the rule errs
  towards ``software``; ``EXOREHAB_SOAK_BASELINE=per-cpu`` watches every CPU.)
- ``software``: every other fault, and the sized ones the baseline does not explain.
  Each fault carries its ``evidence`` (the baseline's worst in the window).

``completed``: sessions that ran their whole length with no fault but the injected
e-stop, were moving at their end (re-armed and started again after the e-stop) and
ended ``stopped`` (or ``completed``) after the bench's stop.

With ``--json`` stdout carries only the JSON; progress goes to stderr. With
``EXOREHAB_ARTIFACTS`` set, the server's log is copied there (``bench_soak_server.log``).
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import http.client
import io
import json
import math
import multiprocessing as mp
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np

from .bench_runtime import launch_serve
from .runtime.cpu import realtime_capacity

__all__ = ["SoakConfig", "bench_soak", "classify", "estop_latency"]

PASSWORD = "bench soak password, long enough"
STALL_US = 500.0  # a bare-loop cycle this late is kept in the stall timeline
MAX_STALLS = 50_000
MAX_RESTARTS = 3  # re-arms after a session's own fault
REST_IN_FLIGHT = 64  # REST requests in flight at most
VIEW_RECONNECTS = 5
DRIVE_SLACK_S = 150.0  # a session's driver gives up this long after its length
HOST_FRACTION = 0.8  # the baseline's stall must be this share of the fault's size
WINDOW_BEFORE_S, WINDOW_AFTER_S = 2.0, 0.25
HEARTBEAT_S = 0.5  # app.runtime.spec.SessionSpec.heartbeat_timeout_s
DT = 1e-3


def _progress(msg: str) -> None:
    print(f"  soak: {msg}", file=sys.stderr, flush=True)


def _env_int(name: str, default: int) -> int:
    raw = os.environ.get(name, "").strip()
    return int(raw) if raw else default


def _env_float(name: str, default: float) -> float:
    raw = os.environ.get(name, "").strip()
    return float(raw) if raw else default


@dataclass(frozen=True)
class SoakConfig:
    sessions: int = 5
    seconds: float = 60.0
    streams: int = 200
    rest_per_s: float = 50.0
    body_mb: float = 10.0
    body_every_s: float = 5.0
    seed: int = 0
    baseline: str = "one"  # one | per-cpu
    views_per_user: int = 4

    @classmethod
    def from_env(cls, **override: Any) -> SoakConfig:
        seed_raw = os.environ.get("EXOREHAB_SOAK_SEED", "").strip()
        values: dict[str, Any] = {
            "sessions": _env_int("EXOREHAB_SOAK_SESSIONS", min(5, realtime_capacity("auto"))),
            "seconds": _env_float("EXOREHAB_SOAK_SECONDS", 60.0),
            "streams": _env_int("EXOREHAB_SOAK_STREAMS", 200),
            "rest_per_s": _env_float("EXOREHAB_SOAK_REST_PER_S", 50.0),
            "body_mb": _env_float("EXOREHAB_SOAK_BODY_MB", 10.0),
            "body_every_s": _env_float("EXOREHAB_SOAK_BODY_EVERY_S", 5.0),
            "seed": int(seed_raw) if seed_raw else random.SystemRandom().randrange(2**31),
            "baseline": os.environ.get("EXOREHAB_SOAK_BASELINE", "one").strip() or "one",
            "views_per_user": _env_int("EXOREHAB_MAX_VIEWS_PER_USER", 4),
        }
        values.update({k: v for k, v in override.items() if v is not None})
        cfg = cls(**values)
        if cfg.sessions < 1 or cfg.seconds < 2 or cfg.streams < 0 or cfg.rest_per_s < 0:
            raise ValueError(f"exorehab bench soak: settings out of range: {cfg}")
        if cfg.baseline not in ("one", "per-cpu"):
            raise ValueError("EXOREHAB_SOAK_BASELINE must be one or per-cpu")
        return cfg


# ------------------------------------------------------------------- pure analysis
def _percentiles(values: list[float]) -> dict[str, float | None]:
    """Nearest-rank p50/p99 and the max [same unit]; None without values."""
    if not values:
        return {"p50": None, "p99": None, "max": None}
    v = sorted(values)

    def rank(p: float) -> float:
        return round(v[max(0, math.ceil(p / 100 * len(v)) - 1)], 2)

    return {"p50": rank(50), "p99": rank(99), "max": round(v[-1], 2)}


def estop_latency(
    t_send: float,
    event_at: float,
    event_session_t: float,
    rows: list[tuple[float, str, list[float]]],
) -> tuple[float, float] | None:
    """``(estop_ms, t_row)``: request → the first telemetry row showing torque off.

    ``rows``: ``(t, state, tau)`` of the session's telemetry (session clock). The first
    row at or after the e-stop event's ``session_t`` (½ ms of rounding allowed) with
    state ``stopped`` and every τ zero is the torque off in telemetry; the e-stop
    event's ``(at, session_t)`` puts the session clock on the wall clock (see the
    module docstring). ``None`` if no such row.
    """
    for t, state, tau in rows:
        if t < event_session_t - 5e-4:
            continue
        if state == "stopped" and all(x == 0.0 for x in tau):
            return round((event_at + (t - event_session_t) - t_send) * 1e3, 2), t
    return None


_GAP = re.compile(r"stalled for (\d+(?:\.\d+)?) ms")
_MISSED = re.compile(r"missed (\d+) periods within one second")
_SILENT = re.compile(r"did not answer for (\d+(?:\.\d+)?) s")


def _fault_size(reason: str) -> tuple[str, float] | None:
    """What a fault's reason says was too long: ``("stall_ms", x)`` or ``("missed", n)``."""
    if m := _GAP.search(reason):
        return "stall_ms", float(m.group(1))
    if m := _MISSED.search(reason):
        return "missed", float(m.group(1))
    if m := _SILENT.search(reason):
        return "stall_ms", float(m.group(1)) * 1e3
    if "heartbeat lost" in reason:
        return "stall_ms", HEARTBEAT_S * 1e3
    return None


def classify(
    reason: str, at: float, stalls: list[tuple[float, float, int]]
) -> tuple[str, dict[str, Any]]:
    """``(cause, evidence)`` of a session's own fault (module docstring: the rule).

    ``at``: the fault event's wall time [unix s]; ``stalls``: the bare loop's
    ``(unix s, lateness µs, missed periods)`` of its cycles ≥ :data:`STALL_US` late.
    """
    size = _fault_size(reason)
    lo, hi = at - WINDOW_BEFORE_S, at + WINDOW_AFTER_S
    near = [s for s in stalls if lo <= s[0] <= hi]
    worst_ms = max((s[1] for s in near), default=0.0) / 1e3
    # the most periods the bare loop missed within any one second of the window
    worst_missed = 0
    j = 0
    total = 0
    for s in near:
        total += s[2]
        while near[j][0] < s[0] - 1.0:
            total -= near[j][2]
            j += 1
        worst_missed = max(worst_missed, total)
    evidence: dict[str, Any] = {
        "baseline_worst_ms": round(worst_ms, 2),
        "baseline_stalled_ms": round(sum(s[1] for s in near if s[1] >= 1e3) / 1e3, 2),
        "baseline_missed_in_1s": worst_missed,
        "window_s": [-WINDOW_BEFORE_S, WINDOW_AFTER_S],
    }
    if size is None:
        return "software", evidence
    kind, x = size
    evidence["fault_" + kind] = x
    if kind == "stall_ms" and worst_ms >= HOST_FRACTION * x:
        return "host", evidence
    if kind == "missed" and worst_missed >= HOST_FRACTION * x:
        return "host", evidence
    return "software", evidence


def _telemetry_file(path: Path) -> list[tuple[float, str, list[float]]]:
    """The rows of the runtime's telemetry file itself (``app.runtime.telemetry``)."""
    from .runtime.states import STATES
    from .runtime.telemetry import GROUPS, read_telemetry

    try:
        _cols, raw = read_telemetry(path)
    except (OSError, ValueError):
        return []
    tau0 = 2 + GROUPS.index("tau") * 7
    out = []
    for row in raw:
        code = int(row[1])
        state = STATES[code] if 0 <= code < len(STATES) else "?"
        out.append((float(row[0]), state, [float(x) for x in row[tau0 : tau0 + 7]]))
    return out


def _telemetry_rows(text: str) -> list[tuple[float, str, list[float]]]:
    reader = csv.DictReader(io.StringIO(text))
    out = []
    for r in reader:
        out.append((float(r["t_s"]), r["state"], [float(r[f"tau_J{j}_Nm"]) for j in range(1, 8)]))
    return out


# ------------------------------------------------------------------- child processes
def _bare_loop(seconds: float, cpu: int | None, stop: Any, out: Any) -> None:
    """The host baseline: a 1 kHz loop with no work (module docstring)."""
    from plant.link import realtime_priority

    from .runner import LogHistogram, RealtimeClock

    if cpu is not None and hasattr(os, "sched_setaffinity"):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {cpu})
    hist = LogHistogram()
    stalls: list[tuple[float, float, int]] = []
    cycles = missed = 0
    t_start = time.time()
    with realtime_priority() as granted:
        clock = RealtimeClock()
        nxt = woke = clock.now()
        for k in range(round(seconds / DT)):  # bounded in count
            if k % 100 == 0 and stop.is_set():
                break
            cycles += 1
            deadline = nxt
            now = clock.now()  # no work: the cycle ends where it woke
            nxt += DT
            miss = 0
            if now > nxt:
                miss = int((now - nxt) / DT) + 1
                nxt += miss * DT
                missed += miss
                late = now - deadline
            else:
                late = woke - deadline
            us = late * 1e6
            hist.add(us)
            if us >= STALL_US and len(stalls) < MAX_STALLS:
                stalls.append((time.time() - us * 1e-6, us, miss))
            woke = clock.wait_until(nxt)
    p50, p99 = hist.percentiles((50, 99))
    out.put(
        {
            "cpu": cpu,
            "sched": "fifo" if granted else "other",
            "cycles": cycles,
            "missed": missed,
            "max_us": round(hist.max_us, 1),
            "p50_us": p50,
            "p99_us": p99,
            "t_start": t_start,
            "stalls": stalls,
        }
    )


def _streams(
    port: int, token: str, sids: list[int], n: int, seconds: float, stop: Any, out: Any
) -> None:
    """``n`` live streams over ``sids``, read until ``stop`` or ``seconds`` (bounded)."""
    import websockets

    counts: dict[str, Any] = {"opened": 0, "messages": 0, "bytes": 0, "closed": {}, "errors": 0}
    deadline = time.monotonic() + seconds

    async def one(i: int, gate: asyncio.Semaphore) -> None:
        sid = sids[i % len(sids)]
        url = f"ws://127.0.0.1:{port}/api/v1/sessions/{sid}/stream?token={token}"
        for _attempt in range(4):  # the first connection and at most 3 reconnections
            if stop.is_set() or time.monotonic() > deadline:
                return
            try:
                async with gate:
                    ws = await websockets.connect(url, max_size=2**24, open_timeout=30)
                counts["opened"] += 1
                if counts["opened"] == 1:
                    out.put(UP)  # the abuse is under way
                async with ws:
                    while not stop.is_set() and time.monotonic() < deadline:
                        try:
                            msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
                        except TimeoutError:
                            continue
                        counts["messages"] += 1
                        counts["bytes"] += len(msg)
                    return
            except websockets.ConnectionClosed as exc:
                code = str(exc.rcvd.code if exc.rcvd is not None else "none")
                counts["closed"][code] = counts["closed"].get(code, 0) + 1
            except (OSError, TimeoutError, websockets.InvalidHandshake):
                counts["errors"] += 1
            await asyncio.sleep(1.0)

    async def main() -> None:
        gate = asyncio.Semaphore(20)  # handshakes at a time
        await asyncio.gather(*(one(i, gate) for i in range(n)), return_exceptions=True)

    with contextlib.suppress(Exception):
        asyncio.run(main())
    out.put(counts)


def _big_body(port: int, size: int, chunked: bool) -> tuple[str, int]:
    """``(status, bytes sent)``: a ``size``-byte body to ``POST /api/v1/sessions``, no
    token; stops sending once the server has answered (or closed)."""
    import select

    head = [
        "POST /api/v1/sessions HTTP/1.1",
        f"Host: 127.0.0.1:{port}",
        "Content-Type: application/json",
        "Connection: close",
        "Transfer-Encoding: chunked" if chunked else f"Content-Length: {size}",
    ]
    sent = 0
    data = b""
    block = b"[" + b"0," * 32767 + b"0"  # 64 KiB of JSON-ish bytes
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(("\r\n".join(head) + "\r\n\r\n").encode())
        deadline = time.monotonic() + 30
        try:
            while sent < size and time.monotonic() < deadline:
                r, _, _ = select.select([s], [], [], 0)
                if r:
                    break
                piece = block[: min(len(block), size - sent)]
                s.sendall(b"%x\r\n%s\r\n" % (len(piece), piece) if chunked else piece)
                sent += len(piece)
            else:
                if chunked:
                    s.sendall(b"0\r\n\r\n")
        except OSError:
            pass
        with contextlib.suppress(OSError):
            while len(data) < 12 and time.monotonic() < deadline:
                got = s.recv(4096)
                if not got:
                    break
                data += got
    status = data[9:12].decode(errors="replace") if data.startswith(b"HTTP/") else "reset"
    return status, sent


def _web(args: dict[str, Any], stop: Any, out: Any) -> None:
    """REST at a rate, the big body, one session viewer, views up to the cap."""
    import websockets.sync.client as wsc
    from websockets.exceptions import ConnectionClosed, WebSocketException

    from .viewer.client import subprotocol

    port, seconds = int(args["port"]), float(args["seconds"])
    base = f"http://127.0.0.1:{port}"
    sids: list[int] = args["sids"]
    deadline = time.monotonic() + seconds
    lock = threading.Lock()
    counts: dict[str, Any] = {
        "rest": {},
        "rest_ms": [],
        "body": {},
        "body_sent_before_answer_mb": [],
        "viewer": {"frames": 0, "bytes": 0, "errors": []},
        "views": {"opened": 0, "frames": 0, "past_cap": None, "errors": []},
    }

    def bump(d: dict[str, Any], key: str) -> None:
        with lock:
            d[key] = d.get(key, 0) + 1

    def rest() -> None:
        """Open loop: request ``k`` is due at ``k / rate`` whatever the answers take, at
        most :data:`REST_IN_FLIGHT` in flight (one due while all are out is counted in
        ``rest_shed`` and not sent): a slow server gets the offered rate."""
        rate = float(args["rest_per_s"])
        if rate <= 0:
            return
        paths = []
        for sid in sids:
            paths += [f"/api/v1/sessions/{sid}"] * 3 + [f"/api/v1/sessions/{sid}/events"]
        paths += ["/api/v1/sessions?limit=20", "/healthz"]
        h = {"Authorization": f"Bearer {args['token']}"}
        total = int(seconds * rate) + 1  # bounded in count

        async def one(c: httpx.AsyncClient, path: str) -> None:
            p0 = time.perf_counter()
            try:
                code = str((await c.get(path)).status_code)
            except httpx.HTTPError as exc:
                code = type(exc).__name__
            bump(counts["rest"], code)
            with lock:
                if len(counts["rest_ms"]) < 100_000:
                    counts["rest_ms"].append((time.perf_counter() - p0) * 1e3)

        async def main() -> None:
            limits = httpx.Limits(max_connections=REST_IN_FLIGHT)
            tasks: set[asyncio.Task[None]] = set()
            async with httpx.AsyncClient(base_url=base, headers=h, timeout=10, limits=limits) as c:
                t0 = time.monotonic()
                for k in range(total):
                    wait = t0 + k / rate - time.monotonic()
                    if wait > 0:
                        await asyncio.sleep(wait)
                    if stop.is_set() or time.monotonic() > deadline:
                        break
                    if len(tasks) >= REST_IN_FLIGHT:
                        bump(counts, "rest_shed")
                        continue
                    task = asyncio.create_task(one(c, paths[k % len(paths)]))
                    tasks.add(task)
                    task.add_done_callback(tasks.discard)
                await asyncio.gather(*tasks, return_exceptions=True)

        asyncio.run(main())

    def body() -> None:
        size = int(float(args["body_mb"]) * 1e6)
        every = float(args["body_every_s"])
        if size <= 0 or every <= 0:
            return
        for k in range(int(seconds / every) + 1):
            if stop.is_set() or time.monotonic() > deadline:
                return
            p0 = time.monotonic()
            try:
                code, sent = _big_body(port, size, chunked=bool(k % 2))
            except OSError as exc:
                code, sent = type(exc).__name__, 0
            bump(counts["body"], f"{'chunked' if k % 2 else 'length'}:{code}")
            counts["body_sent_before_answer_mb"].append(round(sent / 1e6, 3))
            stop.wait(max(0.0, every - (time.monotonic() - p0)))

    def watch(url: str, into: dict[str, Any], first: threading.Event | None = None) -> None:
        """A viser client on ``url``, reading every frame; reconnects as viser's own
        client does (at most :data:`VIEW_RECONNECTS` times, 1 s apart)."""
        for _attempt in range(VIEW_RECONNECTS + 1):
            if stop.is_set() or time.monotonic() > deadline:
                break
            try:
                with wsc.connect(
                    url,
                    subprotocols=[subprotocol()],  # type: ignore[list-item]
                    max_size=2**26,
                    open_timeout=60,
                ) as ws:
                    with lock:
                        into["connects"] = into.get("connects", 0) + 1
                        into.setdefault("log", []).append(
                            [round(time.time() - float(args["t0_unix"]), 1), "connected"]
                        )
                    while not stop.is_set() and time.monotonic() < deadline:
                        try:
                            frame = ws.recv(timeout=1.0)
                        except TimeoutError:
                            continue
                        with lock:
                            into["frames"] += 1
                            into["bytes"] = into.get("bytes", 0) + len(frame)
                        if first is not None:
                            first.set()
            except (WebSocketException, OSError, TimeoutError) as exc:  # e.g. a 500
                with lock:
                    if len(into["errors"]) < 20:
                        t_s = round(time.time() - float(args["t0_unix"]), 1)
                        into["errors"].append(f"t={t_s} s {type(exc).__name__}: {exc}"[:200])
            if first is not None:
                first.set()
            stop.wait(1.0)

    threads: list[threading.Thread] = []

    def view_base(answer: dict[str, Any]) -> str:
        """The 3D view's WebSocket base: the view-token answer's ``viewer_url`` (the
        view's own origin, where the server has one), else the dashboard's."""
        url = str(answer.get("viewer_url") or base)
        u = urlsplit(url)
        if u.hostname not in ("127.0.0.1", "localhost") or u.port is None:
            raise ValueError(f"the soak connects to 127.0.0.1 only, not {url!r}")
        return f"{'wss' if u.scheme == 'https' else 'ws'}://127.0.0.1:{u.port}"

    def viewer() -> None:
        h = {"Authorization": f"Bearer {args['token']}"}
        sid = sids[0]
        try:
            r = httpx.post(f"{base}/api/v1/sessions/{sid}/view-token", headers=h, timeout=60)
            r.raise_for_status()
            tok = r.json()["token"]
            ws_base = view_base(r.json())
        except (httpx.HTTPError, KeyError, ValueError) as exc:
            counts["viewer"]["errors"].append(f"view-token: {exc}"[:200])
            return
        watch(f"{ws_base}/api/v1/sessions/{sid}/viser?token={tok}", counts["viewer"])

    def views() -> None:
        """The second therapist opens exercise views up to the cap (each up, a frame
        read, before the next is asked for), then asks for one more: its view token
        should be refused (429), or else its socket (4429)."""
        h = {"Authorization": f"Bearer {args['view_token']}"}
        cap = int(args["views_per_user"])
        v = counts["views"]
        try:
            ex = httpx.get(f"{base}/api/v1/exercises?limit=100", headers=h, timeout=120)
            ids = [e["id"] for e in ex.json()["items"]][: cap + 1]
        except (httpx.HTTPError, KeyError, ValueError) as exc:
            v["errors"].append(f"exercises: {exc}"[:200])
            return
        for i, eid in enumerate(ids):
            if stop.is_set() or time.monotonic() > deadline:
                return
            try:
                r = httpx.post(f"{base}/api/v1/exercises/{eid}/view-token", headers=h, timeout=120)
                answer = r.json()
                ws_base = view_base(answer) if r.status_code == 200 else ""
            except (httpx.HTTPError, ValueError) as exc:
                v["errors"].append(f"view-token {i + 1}: {exc}"[:200])
                continue
            if i >= cap:  # the one past the cap
                past: dict[str, Any] = {"token": r.status_code, "detail": answer.get("detail")}
                if r.status_code == 200:
                    url = f"{ws_base}/api/v1/exercises/{eid}/viser?token={answer['token']}"
                    past["socket"] = refused_socket(url)
                v["past_cap"] = past
                return
            if r.status_code != 200:
                v["errors"].append(f"view-token {i + 1}: {r.status_code} {answer}"[:200])
                continue
            url = f"{ws_base}/api/v1/exercises/{eid}/viser?token={answer['token']}"
            first = threading.Event()
            t = threading.Thread(target=watch, args=(url, v, first), daemon=True)
            t.start()
            threads.append(t)
            first.wait(120)  # the view is up (or failed) before the next one is asked for
            with lock:
                v["opened"] += 1

    def refused_socket(url: str) -> str:
        try:
            with wsc.connect(
                url,
                subprotocols=[subprotocol()],  # type: ignore[list-item]
                max_size=2**26,
                open_timeout=120,
            ) as ws:
                ws.recv(timeout=60)
                return "not refused: a frame came"
        except ConnectionClosed as exc:
            rc = exc.rcvd
            return "closed" if rc is None else f"{rc.code} {rc.reason}"[:200]
        except (WebSocketException, OSError, TimeoutError) as exc:
            return f"{type(exc).__name__}: {exc}"[:200]

    main = [threading.Thread(target=f, daemon=True) for f in (rest, body, viewer, views)]
    for t in main:
        t.start()
    for _ in range(1200):  # ≤ 120 s: up once a body and a request have had their answers
        with lock:
            up = (counts["body"] or float(args["body_mb"]) <= 0) and (
                counts["rest_ms"] or float(args["rest_per_s"]) <= 0
            )
        if up or stop.is_set():
            break
        time.sleep(0.1)
    out.put(UP)
    for t in main:
        t.join(seconds + 60)
    stop.wait(max(0.0, deadline - time.monotonic()))
    for t in threads:
        t.join(5)
    rest_ms = sorted(counts.pop("rest_ms"))
    counts["rest_p50_ms"] = round(rest_ms[len(rest_ms) // 2], 1) if rest_ms else None
    counts["rest_p99_ms"] = round(rest_ms[int(len(rest_ms) * 0.99)], 1) if rest_ms else None
    counts["rest_total"] = len(rest_ms)
    out.put(counts)


UP = {"up": True}
"""What an abuse child puts on its queue once its abuse is under way (before its result)."""


def _wait_up(children: list[tuple[str, Any, Any]], names: tuple[str, ...], timeout: float) -> None:
    """Wait (bounded) for each child named in ``names`` to say its abuse is under way, so
    that every session starts under all of it however slowly the children start."""
    deadline = time.monotonic() + timeout
    for name, _proc, q in children:
        if name in names:
            with contextlib.suppress(Exception):
                q.get(timeout=max(0.1, deadline - time.monotonic()))


def _collect(proc: Any, q: Any, timeout: float) -> dict[str, Any] | None:
    """A child's result (``None`` if it gave none in time); it is ended by its PID."""
    result: dict[str, Any] | None = None
    deadline = time.monotonic() + timeout
    with contextlib.suppress(Exception):
        result = q.get(timeout=timeout)
        while result == UP:  # not taken by _wait_up (it gave up waiting)
            result = q.get(timeout=max(0.1, deadline - time.monotonic()))
    proc.join(10)
    if proc.is_alive():
        proc.terminate()  # only a process this bench started, by its handle (PID)
        proc.join(5)
    return result


# ------------------------------------------------------------------- the server
class _Server:
    """``exorehab serve`` on 127.0.0.1 with its own data directory (as bench_runtime)."""

    def __init__(self, data: Path, cfg: SoakConfig) -> None:
        keep = (
            "EXOREHAB_RT_CPU",
            "EXOREHAB_DEADLINE_MAX_MISSED_PER_S",
            "EXOREHAB_DEADLINE_MAX_GAP_MS",
        )
        self.env = {
            k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_") or k in keep
        }
        cap = str(max(64, cfg.streams + 16))
        self.env.update(
            EXOREHAB_DATA_DIR=str(data),
            EXOREHAB_ENV="development",
            EXOREHAB_MAX_STREAMS_PER_USER=cap,
            EXOREHAB_MAX_STREAMS=cap,
            EXOREHAB_MAX_VIEWS_PER_USER=str(cfg.views_per_user),
        )
        self.proc, self.port, self.log = launch_serve(data, self.env, PASSWORD)
        self.base = f"http://127.0.0.1:{self.port}"
        self.token = self.login("bench")
        self.h = {"Authorization": f"Bearer {self.token}"}
        r = httpx.post(
            f"{self.base}/api/v1/users",
            headers=self.h,
            timeout=30,
            json={"username": "soakviews", "password": PASSWORD, "role": "therapist"},
        )
        r.raise_for_status()
        self.view_token = self.login("soakviews")
        self.patient = httpx.post(
            f"{self.base}/api/v1/patients",
            headers=self.h,
            timeout=30,
            json={
                "code": "SOAK",
                "height_m": 1.75,
                "mass_kg": 75,
                "arm_side": "right",
                "mas_level": 0,
            },
        ).json()["id"]

    def login(self, username: str) -> str:
        r = httpx.post(
            f"{self.base}/api/v1/auth/token",
            data={"username": username, "password": PASSWORD},
            timeout=30,
        )
        r.raise_for_status()
        return str(r.json()["access_token"])

    def session(self, seconds: float) -> int:
        reps = int(np.ceil(seconds / 9.0)) + 2  # elbow flexion, ~9 s a cycle
        r = httpx.post(
            f"{self.base}/api/v1/sessions",
            headers=self.h,
            timeout=60,
            json={
                "patient_id": self.patient,
                "controller": "rbf-ftsmc-pp",
                "clock": "realtime",
                "exercises": [{"exercise_id": "elbow-flexion", "repetitions": reps}],
            },
        )
        r.raise_for_status()
        return int(r.json()["id"])

    def close(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
        self.log.close()
        artifacts = os.environ.get("EXOREHAB_ARTIFACTS")
        if artifacts:  # the server's log outlives the data directory (CI uploads it)
            with contextlib.suppress(OSError):
                Path(artifacts).mkdir(parents=True, exist_ok=True)
                log = Path(self.log.name).read_bytes()
                (Path(artifacts) / "bench_soak_server.log").write_bytes(log)


# ------------------------------------------------------------------- the sessions
@dataclass
class _Soaked:
    id: int
    estop_after_s: float
    t0_unix: float = 0.0  # the soak's start (the t_s of every figure)
    first_start: float | None = None  # unix s: its first "start" in the journal
    jstate: str = "created"  # its state as the runtime journals it
    journal: list[dict[str, Any]] = field(default_factory=list)
    runs: list[dict[str, Any]] = field(default_factory=list)  # each run's final loop_health
    press: dict[str, Any] | None = None
    handled: int = 0  # journal entries the driver has acted on
    errors: list[str] = field(default_factory=list)
    final_state: str | None = None
    ran_s: float = 0.0
    actions: list[list[Any]] = field(default_factory=list)  # [t_s, what, result, took_s]
    reached_end: bool = False  # moving at its end (the bench stopped it) or completed

    def log(self, what: str, result: Any, took: float) -> None:
        if len(self.actions) < 100:
            t_s = round(time.time() - self.t0_unix, 2)
            self.actions.append([t_s, what, result, round(took, 2)])


class _Soak:
    """The sessions' drivers (REST, through the flooded web server) and the watcher.

    The **watcher** tails the runtime's journal (``<data>/runtime/journal.jsonl``,
    :mod:`app.runtime.journal`; the bench owns the data directory) every 20 ms, so it
    knows each session's state and its first start without asking the web server, and
    presses each session's STOP at its time (its first start + ``estop_after_s``, once
    it is running). A **driver** per session starts it, and after the STOP (or a fault
    of its own) keeps the run's loop health, re-arms and starts it again, and stops it
    at its end (its first start + ``seconds``): those go through the web server, as a
    therapist's would, and take what the flood makes them take (``actions``).
    """

    def __init__(self, server: _Server, cfg: SoakConfig, data: Path) -> None:
        self.server, self.cfg = server, cfg
        self.journal_path = data / "runtime" / "journal.jsonl"
        self.rng = random.Random(cfg.seed)
        self.sessions: list[_Soaked] = []
        self.by_id: dict[int, _Soaked] = {}
        self.changed = threading.Condition()
        self.done = threading.Event()
        self.estop_urls: dict[int, str] = {}

    def add(self, sid: int, after: float) -> None:
        s = _Soaked(sid, after)
        self.sessions.append(s)
        self.by_id[sid] = s

    # ------------------------------------------------------------- the watcher
    def watch(self, until: float) -> None:
        offset = 0
        buf = b""
        while not self.done.is_set() and time.monotonic() < until:
            with contextlib.suppress(OSError):
                with open(self.journal_path, "rb") as f:
                    f.seek(offset)
                    chunk = f.read()
                offset += len(chunk)
                buf += chunk
            *lines, buf = buf.split(b"\n")  # a torn last line waits for its end
            if lines:
                with self.changed:
                    for line in lines:
                        with contextlib.suppress(ValueError):
                            self._entry(json.loads(line))
                    self.changed.notify_all()
            self._maybe_press()
            time.sleep(0.02)

    def _entry(self, e: dict[str, Any]) -> None:
        s = self.by_id.get(int(e.get("session") or 0))
        if s is None:
            return
        s.journal.append(e)
        s.jstate = str(e.get("state"))
        if e.get("event") == "start" and s.first_start is None:
            s.first_start = float(e["ts"])

    def _maybe_press(self) -> None:
        now = time.time()
        for s in self.sessions:
            if s.press is not None or s.first_start is None or s.jstate != "running":
                continue
            if now < s.first_start + s.estop_after_s:
                continue
            url = self.estop_urls.get(s.id)
            try:
                if url is None:
                    raise RuntimeError("no estop_url")
                press = self._press(url)
            except (OSError, ValueError, RuntimeError, http.client.HTTPException) as exc:
                press = {"skipped": f"{type(exc).__name__}: {exc}"[:200]}
            with self.changed:
                s.press = press
                self.changed.notify_all()
            s.log("estop", press.get("state"), float(press.get("answer_ms") or 0) / 1e3)

    def _press(self, url: str) -> dict[str, Any]:
        """One STOP to the runtime's listener, timed (module docstring)."""
        u = urlsplit(url)
        if u.hostname not in ("127.0.0.1", "localhost") or u.port is None:
            raise RuntimeError(f"the soak posts to 127.0.0.1 only, not {url!r}")
        body = json.dumps({"token": self.server.token}).encode()
        conn = http.client.HTTPConnection("127.0.0.1", u.port, timeout=10)
        try:
            t_send = time.time()
            p0 = time.perf_counter()
            conn.request("POST", u.path, body=body, headers={"Content-Type": "text/plain"})
            resp = conn.getresponse()
            data = resp.read()
            answer_ms = (time.perf_counter() - p0) * 1e3
        finally:
            conn.close()
        ans = json.loads(data) if data else {}
        received = ans.get("received_unix_ms")
        return {
            "t_send": t_send,
            "status": resp.status,
            "answer_ms": round(answer_ms, 2),
            "receipt_ms": None if received is None else round(received - t_send * 1e3, 2),
            "listener_ms": ans.get("elapsed_ms"),
            "state": ans.get("state"),
            "latched": ans.get("latched"),
        }

    # ------------------------------------------------------------- the drivers
    def _client(self) -> httpx.Client:
        return httpx.Client(base_url=self.server.base, headers=self.server.h, timeout=60)

    def _act(self, c: httpx.Client, s: _Soaked, action: str) -> str | None:
        p0 = time.monotonic()
        out: str | None = None
        try:
            r = c.post(f"/api/v1/sessions/{s.id}/{action}")
        except httpx.HTTPError as exc:
            s.errors.append(f"{action}: {type(exc).__name__}: {exc}"[:200])
        else:
            if r.status_code == 409 and action == "stop" and s.jstate == "completed":
                out = "completed"  # the plan ended while the stop was on its way
            elif r.status_code != 200:
                s.errors.append(f"{action}: {r.status_code} {r.text[:160]}")
            else:
                out = str(r.json().get("state"))
        s.log(action, out, time.monotonic() - p0)
        return out

    def _end_run(self, c: httpx.Client, s: _Soaked) -> dict[str, Any] | None:
        """Keep the run's final loop health (the control process keeps it until a start)."""
        p0 = time.monotonic()
        st: dict[str, Any] | None = None
        with contextlib.suppress(httpx.HTTPError, ValueError):
            r = c.get(f"/api/v1/sessions/{s.id}")
            st = dict(r.json()) if r.status_code == 200 else None
        if st is not None and st.get("loop_health"):
            s.runs.append(dict(st["loop_health"]))
        s.log("loop_health", None if st is None else st.get("state"), time.monotonic() - p0)
        return st

    def _restart(self, c: httpx.Client, s: _Soaked) -> None:
        self._end_run(c, s)
        if self._act(c, s, "rearm") == "armed":
            self._act(c, s, "start")

    def drive(self, s: _Soaked) -> None:
        """Start; after the STOP (or a fault of its own) re-arm and start; stop at the end."""
        cfg = self.cfg
        limit = time.monotonic() + cfg.seconds + DRIVE_SLACK_S  # a bound on everything below
        with self._client() as c:
            if self._act(c, s, "start") is None:
                s.final_state = "start failed"
                return
            restarts = 0
            pressed_handled = False
            for _ in range(10_000):  # bounded; each pass waits ≤ 0.25 s or acts
                if time.monotonic() > limit:
                    s.errors.append("the soak's time bound passed")
                    break
                end = None if s.first_start is None else s.first_start + cfg.seconds
                if end is not None and time.time() >= end:
                    break
                with self.changed:
                    self.changed.wait(0.25)
                    state, press = s.jstate, s.press
                    new = s.journal[s.handled :]
                    s.handled = len(s.journal)
                if press is not None and not pressed_handled:
                    pressed_handled = True
                    if "t_send" in press:
                        self._restart(c, s)
                    continue
                own = [e for e in new if e.get("event") == "fault"]
                if own and state in ("faulted", "stopped") and restarts < MAX_RESTARTS:
                    if end is not None and time.time() > end - 1.0:
                        break
                    restarts += 1
                    self._restart(c, s)
                    continue
                if state == "completed":
                    break
            s.reached_end = s.jstate in ("running", "paused", "completed")
            if s.jstate in ("running", "paused"):
                self._act(c, s, "stop")
                self._end_run(c, s)
            elif s.jstate in ("stopped", "faulted", "completed"):
                self._end_run(c, s)
            stopped = [float(e["ts"]) for e in s.journal if e.get("event") in ("stop", "complete")]
            if s.first_start is not None:
                s.ran_s = round((stopped[-1] if stopped else time.time()) - s.first_start, 2)
            s.final_state = s.jstate

    def progress(self, t0: float) -> None:
        last = time.monotonic()
        while not self.done.wait(1.0):
            if time.monotonic() - last < 10.0:
                continue
            last = time.monotonic()
            states: dict[str, int] = {}
            for s in self.sessions:
                states[s.jstate] = states.get(s.jstate, 0) + 1
            pressed = sum(1 for s in self.sessions if s.press is not None)
            own = sum(1 for s in self.sessions for e in s.journal if e.get("event") == "fault")
            _progress(
                f"t={time.monotonic() - t0:.0f} s, sessions {states}, e-stops "
                f"{pressed}/{len(self.sessions)}, own faults {own}"
            )


def _loop_summary(sessions: list[_Soaked]) -> dict[str, Any]:
    runs = [h for s in sessions for h in s.runs]

    def top(key: str) -> float | None:
        vals = [float(h[key]) for h in runs if h.get(key) is not None]
        return round(max(vals), 1) if vals else None

    cycles = sum(int(h.get("cycles") or 0) for h in runs)
    missed = sum(int(h.get("missed_deadlines") or 0) for h in runs)
    run_s = (cycles + missed) * DT
    return {
        "lateness_p99_us": top("lateness_p99_us"),
        "lateness_max_us": top("lateness_max_us"),
        "missed_per_s": round(missed / run_s, 3) if run_s > 0 else None,
        "own_cost_us": top("own_cost_p99_us"),
        "own_cost_max_us": top("own_cost_max_us"),
        "lateness_p50_us": top("lateness_p50_us"),
        "missed_deadlines": missed,
        "cycles": cycles,
        "runs": len(runs),
        "sched": sorted({str(h.get("sched")) for h in runs}),
    }


def bench_soak(
    sessions: int | None = None,
    seconds: float | None = None,
    streams: int | None = None,
    rest_per_s: float | None = None,
    body_mb: float | None = None,
    body_every_s: float | None = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """The soak (module docstring); arguments override the environment settings."""
    cfg = SoakConfig.from_env(
        sessions=sessions,
        seconds=seconds,
        streams=streams,
        rest_per_s=rest_per_s,
        body_mb=body_mb,
        body_every_s=body_every_s,
        seed=seed,
    )
    _progress(
        f"{cfg.sessions} × {cfg.seconds:g} s, {cfg.streams} streams, {cfg.rest_per_s:g} REST/s, "
        f"{cfg.body_mb:g} MB every {cfg.body_every_s:g} s, seed {cfg.seed}"
    )
    switch = sys.getswitchinterval()
    sys.setswitchinterval(5e-4)  # this process's STOP thread never waits 5 ms for the GIL
    try:
        with tempfile.TemporaryDirectory(prefix="exorehab-soak-") as d:
            server = _Server(Path(d), cfg)
            try:
                return _soak(server, cfg, Path(d))
            finally:
                server.close()
    finally:
        sys.setswitchinterval(switch)


def _soak(server: _Server, cfg: SoakConfig, data: Path) -> dict[str, Any]:
    soak = _Soak(server, cfg, data)
    for _ in range(cfg.sessions):
        sid = server.session(cfg.seconds)
        soak.add(sid, round(soak.rng.uniform(0.2, 0.7) * cfg.seconds, 3))
        url = httpx.get(f"{server.base}/api/v1/sessions/{sid}", headers=server.h, timeout=60)
        soak.estop_urls[sid] = str(url.json()["estop_url"])
    sids = [s.id for s in soak.sessions]
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    budget = cfg.seconds + 720.0  # every child ends by then anyway (normally: when told)
    from .runtime.cpu import allowed_cpus, resolve_rt_cpu

    rt_cpu = resolve_rt_cpu(os.environ.get("EXOREHAB_RT_CPU", "off"))
    cpus: list[int | None] = list(sorted(allowed_cpus())) if cfg.baseline == "per-cpu" else [rt_cpu]
    children: list[tuple[str, Any, Any]] = []
    t0_unix = time.time() + min(5.0, cfg.seconds / 4)  # the abuse is up before the first start
    for cpu in cpus:
        q = ctx.Queue()
        p = ctx.Process(target=_bare_loop, args=(budget, cpu, stop, q), daemon=True)
        p.start()
        children.append(("baseline", p, q))
    q = ctx.Queue()
    p = ctx.Process(
        target=_streams,
        args=(server.port, server.token, sids, cfg.streams, budget, stop, q),
        daemon=True,
    )
    p.start()
    children.append(("streams", p, q))
    web_args = {
        "port": server.port,
        "seconds": budget,
        "sids": sids,
        "token": server.token,
        "view_token": server.view_token,
        "rest_per_s": cfg.rest_per_s,
        "body_mb": cfg.body_mb,
        "body_every_s": cfg.body_every_s,
        "views_per_user": cfg.views_per_user,
        "t0_unix": t0_unix,
    }
    q = ctx.Queue()
    p = ctx.Process(target=_web, args=(web_args, stop, q), daemon=True)
    p.start()
    children.append(("web", p, q))
    results: dict[str, list[dict[str, Any]]] = {"baseline": [], "streams": [], "web": []}
    try:
        if cfg.streams > 0:
            _wait_up(children, ("streams",), 180.0)
        _wait_up(children, ("web",), 180.0)
        time.sleep(max(0.0, t0_unix - time.time()))
        t0 = time.monotonic()
        for s in soak.sessions:
            s.t0_unix = t0_unix
        _progress(f"sessions {sids} starting under load")
        prog = threading.Thread(target=soak.progress, args=(t0,), daemon=True)
        prog.start()
        watcher = threading.Thread(target=soak.watch, args=(t0 + budget,), daemon=True)
        watcher.start()
        drivers = [threading.Thread(target=soak.drive, args=(s,)) for s in soak.sessions]
        for t in drivers:
            t.start()
        for t in drivers:
            t.join(cfg.seconds + DRIVE_SLACK_S + 120)
        soak.done.set()
        watcher.join(5)
        _progress("sessions done; collecting")
    finally:
        stop.set()
        for name, proc, queue in children:
            r = _collect(proc, queue, 90)
            if r is not None:
                results[name].append(r)
    return _report(server, cfg, data, soak, results, t0_unix)


def _report(
    server: _Server,
    cfg: SoakConfig,
    data: Path,
    soak: _Soak,
    results: dict[str, list[dict[str, Any]]],
    t0_unix: float,
) -> dict[str, Any]:
    stalls = sorted(st for b in results["baseline"] for st in b.get("stalls", []))
    faults: list[dict[str, Any]] = []
    stops: list[float] = []
    answers: list[float] = []
    receipts: list[float] = []
    per_session = []
    with httpx.Client(base_url=server.base, headers=server.h, timeout=30) as c:
        for s in soak.sessions:
            # the timeline as the runtime journalled it (exact times; the API's
            # GET /sessions/{id}/events is the same entries, ingested: counted as a check)
            api_events: list[Any] | None = None
            rows: list[tuple[float, str, list[float]]] = []
            source = "api"
            with contextlib.suppress(httpx.HTTPError, ValueError):
                ev = c.get(f"/api/v1/sessions/{s.id}/events")
                api_events = list(ev.json().get("events", []))
            try:
                r = c.get(f"/api/v1/sessions/{s.id}/telemetry", params={"format": "csv"})
                rows = _telemetry_rows(r.text) if r.status_code == 200 else []
            except (httpx.HTTPError, ValueError):
                # the web server does not answer: the runtime's own telemetry file
                rows, source = _telemetry_file(data / "telemetry" / f"session-{s.id}"), "file"
            press = dict(s.press or {})
            matched = None
            if "t_send" in press:
                for e in s.journal:
                    if e.get("event") == "estop" and float(e["ts"]) >= press["t_send"] - 0.01:
                        matched = e
                        break
            for e in s.journal:
                if e.get("event") not in ("fault", "estop", "abort"):
                    continue
                at = float(e["ts"])
                entry: dict[str, Any] = {
                    "session": s.id,
                    "reason": e.get("reason") or str(e.get("event")),
                    "t_s": round(at - t0_unix, 3),
                }
                if e is matched:
                    entry["cause"] = "injected"
                else:
                    entry["cause"], entry["evidence"] = classify(entry["reason"], at, stalls)
                faults.append(entry)
            if matched is not None and matched.get("session_t") is not None:
                lat = estop_latency(
                    press["t_send"], float(matched["ts"]), float(matched["session_t"]), rows
                )
                if lat is not None:
                    press["estop_ms"], press["telemetry_t"] = lat
                    stops.append(lat[0])
                press["event_session_t"] = matched["session_t"]
            if press.get("answer_ms") is not None:
                answers.append(float(press["answer_ms"]))
            if press.get("receipt_ms") is not None:
                receipts.append(float(press["receipt_ms"]))
            if "t_send" in press:
                press["t_s"] = round(press.pop("t_send") - t0_unix, 3)
            own = [f for f in faults if f["session"] == s.id and f["cause"] != "injected"]
            completed = (
                s.reached_end
                and s.ran_s >= cfg.seconds - 0.5
                and not own
                and s.final_state in ("stopped", "completed")
            )
            s_loop = _loop_summary([s])
            per_session.append(
                {
                    "id": s.id,
                    "estop_after_s": s.estop_after_s,
                    "estop": press,
                    "runs": len(s.runs),
                    "ran_s": s.ran_s,
                    "final_state": s.final_state,
                    "completed": completed,
                    "telemetry_rows": len(rows),
                    "events": {
                        "journal": len(s.journal),
                        "api": None if api_events is None else len(api_events),
                    },
                    "telemetry_from": source,
                    "loop": {
                        k: s_loop[k]
                        for k in (
                            "lateness_p99_us",
                            "lateness_max_us",
                            "missed_deadlines",
                            "own_cost_us",
                        )
                    },
                    "errors": s.errors[:10],
                    "actions": s.actions,
                }
            )
    base = results["baseline"]
    t_ref = t0_unix
    worst = sorted(stalls, key=lambda st: -st[1])[:20]
    host_baseline = {
        "bare_loop_max_us": max((b["max_us"] for b in base), default=None),
        "lateness_p50_us": max((b["p50_us"] for b in base), default=None),
        "lateness_p99_us": max((b["p99_us"] for b in base), default=None),
        "missed": sum(b["missed"] for b in base),
        "cycles": sum(b["cycles"] for b in base),
        "processes": [{"cpu": b["cpu"], "sched": b["sched"], "max_us": b["max_us"]} for b in base],
        "stalls_over_1ms": sum(1 for st in stalls if st[1] >= 1000),
        "stalls_over_10ms": sum(1 for st in stalls if st[1] >= 10_000),
        "timeline": [[round(st[0] - t_ref, 3), round(st[1], 1)] for st in sorted(worst)],
    }
    streams = results["streams"][0] if results["streams"] else {}
    web = results["web"][0] if results["web"] else {}
    return {
        "sessions": cfg.sessions,
        "realtime_capacity": realtime_capacity("auto"),
        "completed": sum(1 for p in per_session if p["completed"]),
        "faults": faults,
        "estop_ms": _percentiles(stops),
        "estop_method": "request -> first 100 Hz telemetry row stopped with zero torque; "
        "session clock on the wall clock at the journalled estop event's (ts, session_t)",
        "estop_split_ms": {"answer": _percentiles(answers), "receipt": _percentiles(receipts)},
        "estops": len(stops),
        "loop": _loop_summary(soak.sessions),
        "host_baseline": host_baseline,
        "load": {"streams": streams, "web": web},
        "settings": {
            "sessions": cfg.sessions,
            "seconds": cfg.seconds,
            "streams": cfg.streams,
            "rest_per_s": cfg.rest_per_s,
            "body_mb": cfg.body_mb,
            "body_every_s": cfg.body_every_s,
            "seed": cfg.seed,
            "baseline": cfg.baseline,
            "views_per_user": cfg.views_per_user,
            "stream_caps_raised_to": int(server.env["EXOREHAB_MAX_STREAMS"]),
            "rt_cpu": server.env.get("EXOREHAB_RT_CPU", "off"),
        },
        "per_session": per_session,
        "loadavg": [round(x, 2) for x in os.getloadavg()],
    }
