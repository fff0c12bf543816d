"""``exorehab bench --only runtime``: the 1 kHz session loop, idle and under load.

A real ``exorehab serve`` on 127.0.0.1 (its own data directory, a free port) runs a
passive session in real time with the 7-DoF ``rbf-ftsmc-pp`` for ``seconds`` (60 by
default), twice:

- ``idle``: nothing else happens;
- ``loaded``: meanwhile, all bounded in count and time and on 127.0.0.1, 50 REST
  requests a second (``GET /sessions/{id}``), 3 WebSocket stream subscribers, and a
  viser server in this process updating the arm at 30 Hz.

``exorehab bench --only viewer`` (:func:`bench_viewer`) runs the same realtime session
twice more, ``without`` and ``with_viewer``: one client watching the session's 3D view
through the dashboard's relay (``WS /api/v1/sessions/{id}/viser``), so the server
process runs the view's viser server and its ~30 Hz scene updates; it reports the
frames and bytes the client received, and ``scene_update_us``, the median cost of one
``ArmScene.update`` (arm + ghost + trail + markers) measured in this process.

The figures come from the control process itself (``app.runner.LoopStats``), read
at the end of the run: over the whole run, ``lateness_p50_us``, ``lateness_p99_us``,
``lateness_max_us`` (every cycle against its own deadline, overruns included: the
worst cycle), ``missed_deadlines``, ``cycles``, and the loop's own work per period,
``own_cost_p50_us``, ``own_cost_p99_us``, ``own_cost_max_us``; over the last whole
second, ``missed_per_s`` and ``rate_hz``; ``seconds`` of wall time; ``sched`` (fifo |
other) and ``cpu`` (the CPU the loop was pinned to). ``EXOREHAB_RT_CPU=off`` runs the
same bench unpinned (app.runtime.cpu).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

__all__ = ["bench_runtime", "bench_viewer"]

PASSWORD = "bench admin password, long enough"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def launch_serve(
    data: Path, env: dict[str, str], password: str, ready_s: float = 90.0
) -> tuple[subprocess.Popen[bytes], int, Any]:
    """A real ``exorehab serve`` on 127.0.0.1 (a free port) with the admin ``bench``:
    ``(process, port, log file)`` once ``/readyz`` answers 200 (the benches' one way
    to start a server). Raises ``RuntimeError`` with the log's tail if it exits."""
    port = _free_port()
    exe = [sys.executable, "-m", "app.cli"]
    subprocess.run(
        [*exe, "admin", "create", "--username", "bench", "--password-stdin"],
        input=password.encode(),
        env=env,
        check=True,
        capture_output=True,
    )
    log = open(data / "server.log", "ab")  # noqa: SIM115 - the child's stdout
    proc = subprocess.Popen(
        [*exe, "serve", "--host", "127.0.0.1", "--port", str(port)],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    deadline = time.monotonic() + ready_s
    while time.monotonic() < deadline:
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return proc, port, log
        if proc.poll() is not None:
            log.close()
            tail = (data / "server.log").read_text(errors="replace")[-2000:]
            raise RuntimeError(f"exorehab serve exited ({proc.returncode}):\n{tail}")
        time.sleep(0.2)
    return proc, port, log  # not ready in time: the caller's first request says so


class _Server:
    def __init__(self, data: Path) -> None:
        # the machine's EXOREHAB_* stay out, except the real-time settings under study
        keep = (
            "EXOREHAB_RT_CPU",
            "EXOREHAB_DEADLINE_MAX_MISSED_PER_S",
            "EXOREHAB_DEADLINE_MAX_GAP_MS",
        )
        self.env = {
            k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_") or k in keep
        }
        self.env.update(EXOREHAB_DATA_DIR=str(data), EXOREHAB_ENV="development")
        self.proc, self.port, self.log = launch_serve(data, self.env, PASSWORD, 60.0)
        self.base = f"http://127.0.0.1:{self.port}"
        tok = httpx.post(
            f"{self.base}/api/v1/auth/token",
            data={"username": "bench", "password": PASSWORD},
            timeout=10,
        )
        self.token = tok.json()["access_token"]
        self.h = {"Authorization": f"Bearer {self.token}"}
        self.patient = httpx.post(
            f"{self.base}/api/v1/patients",
            headers=self.h,
            timeout=10,
            json={
                "code": "BENCH",
                "height_m": 1.75,
                "mass_kg": 75,
                "arm_side": "right",
                "mas_level": 0,
            },
        ).json()["id"]

    def session(self, seconds: float) -> int:
        reps = int(np.ceil(seconds / 9.0)) + 1  # elbow flexion, ~9 s a cycle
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

    def act(self, sid: int, action: str) -> dict[str, Any]:
        return httpx.post(
            f"{self.base}/api/v1/sessions/{sid}/{action}", headers=self.h, timeout=120
        ).json()

    def status(self, sid: int) -> dict[str, Any]:
        return httpx.get(f"{self.base}/api/v1/sessions/{sid}", headers=self.h, timeout=10).json()

    def close(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


def _load(server: _Server, sid: int, seconds: float, stop: threading.Event) -> dict[str, int]:
    """50 req/s REST + 3 stream subscribers + viser at 30 Hz, until ``stop``."""
    counts = {"rest": 0, "ws_messages": 0, "viser_updates": 0}

    def rest() -> None:
        with httpx.Client(headers=server.h, timeout=5) as c:
            for _ in range(int(seconds * 50) + 50):  # bounded in count
                if stop.is_set():
                    return
                t0 = time.monotonic()
                with contextlib.suppress(httpx.HTTPError):
                    c.get(f"{server.base}/api/v1/sessions/{sid}")
                    counts["rest"] += 1
                time.sleep(max(0.0, 0.02 - (time.monotonic() - t0)))

    async def subscriber() -> None:
        import websockets

        url = f"ws://127.0.0.1:{server.port}/api/v1/sessions/{sid}/stream?token={server.token}"
        async with websockets.connect(url, max_size=None) as ws:
            while not stop.is_set():
                await asyncio.wait_for(ws.recv(), timeout=5)
                counts["ws_messages"] += 1

    def streams() -> None:
        async def main() -> None:
            await asyncio.gather(*(subscriber() for _ in range(3)), return_exceptions=True)

        asyncio.run(main())

    def viser_updates() -> None:
        import viser
        from viser.extras import ViserUrdf

        from plant import MODELS_DIR

        with contextlib.redirect_stdout(sys.stderr):  # viser prints a banner; stdout is JSON
            vs = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            arm = ViserUrdf(vs, MODELS_DIR / "ets_marse.urdf", root_node_name="/arm")
            k = 0
            while not stop.is_set() and k < seconds * 30 + 30:
                arm.update_cfg(np.radians([0, 20, 0, 60 + 30 * np.sin(k / 30), 0, 0, 0]))
                counts["viser_updates"] += 1
                k += 1
                time.sleep(1 / 30)
        finally:
            with contextlib.redirect_stdout(sys.stderr):
                vs.stop()

    threads = [threading.Thread(target=f, daemon=True) for f in (rest, streams, viser_updates)]
    for t in threads:
        t.start()
    stop.wait(seconds + 5)
    for t in threads:
        t.join(10)
    return counts


def _watch(server: _Server, sid: int, seconds: float) -> dict[str, int]:
    """One viser client on the session's relayed 3D view for ``seconds`` (bounded)."""
    import websockets.sync.client as wsc

    from .viewer.client import subprotocol

    counts = {"viewer_frames": 0, "viewer_bytes": 0}
    url = f"ws://127.0.0.1:{server.port}/api/v1/sessions/{sid}/viser?token={server.token}"
    deadline = time.monotonic() + seconds
    with wsc.connect(url, subprotocols=[subprotocol()], max_size=2**26, open_timeout=30) as ws:  # type: ignore[list-item]
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = ws.recv(timeout=left)
            except TimeoutError:
                break
            counts["viewer_frames"] += 1
            counts["viewer_bytes"] += len(frame)
    return counts


def _run(server: _Server, seconds: float, loaded: bool, viewer: bool = False) -> dict[str, Any]:
    sid = server.session(seconds)
    server.act(sid, "start")
    t0 = time.monotonic()
    stop = threading.Event()
    counts: dict[str, int] = {}
    if viewer:
        counts = _watch(server, sid, seconds)
    elif loaded:
        timer = threading.Timer(seconds, stop.set)
        timer.start()
        counts = _load(server, sid, seconds, stop)
        timer.cancel()
    else:
        time.sleep(seconds)
    wall = time.monotonic() - t0
    st = server.status(sid)
    server.act(sid, "stop")
    h = st.get("loop_health") or {}
    out = {
        k: h.get(k)
        for k in (
            "lateness_p50_us",
            "lateness_p99_us",
            "lateness_max_us",
            "missed_deadlines",
            "missed_per_s",
            "rate_hz",
            "own_cost_p50_us",
            "own_cost_p99_us",
            "own_cost_max_us",
            "cycles",
            "sched",
            "cpu",
        )
    }
    out["seconds"] = round(wall, 2)
    out["state_at_end"] = st["state"]
    if st.get("fault"):
        out["fault"] = st["fault"]
    out.update(counts)
    return out


def bench_runtime(seconds: float = 60.0) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as d:
        server = _Server(Path(d))
        try:
            return {"idle": _run(server, seconds, False), "loaded": _run(server, seconds, True)}
        finally:
            server.close()


def _scene_update_us(n: int = 300) -> float:
    """Median cost [µs] of one ``ArmScene.update`` (arm + ghost + a trail point + markers)."""
    import viser

    from plant import load_robot

    from .viewer.scene import ArmScene

    with contextlib.redirect_stdout(sys.stderr):  # viser prints a banner; stdout is JSON
        vs = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        robot = load_robot("ets-marse")
        scene = ArmScene(vs, robot, robot.lower, robot.upper)
        q = np.radians([0.0, 20.0, 0.0, 60.0, 0.0, 0.0, 0.0])
        times = []
        for k in range(n):
            qk = q + 0.3 * np.sin(k / 30)
            t = time.perf_counter()
            scene.update(qk, q)
            times.append(time.perf_counter() - t)
        return round(float(np.median(times)) * 1e6, 1)
    finally:
        with contextlib.redirect_stdout(sys.stderr):
            vs.stop()


def bench_viewer(seconds: float = 30.0) -> dict[str, Any]:
    """The realtime loop without and with one relayed 3D-view client (see above)."""
    with tempfile.TemporaryDirectory() as d:
        server = _Server(Path(d))
        try:
            return {
                "without": _run(server, seconds, False),
                "with_viewer": _run(server, seconds, False, viewer=True),
                "scene_update_us": _scene_update_us(),
            }
        finally:
            server.close()
