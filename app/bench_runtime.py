"""``exorehab bench --only runtime``: the 1 kHz session loop, idle and under load.

A real ``exorehab serve`` on 127.0.0.1 (its own data directory, a free port) runs a
passive session in real time with the 7-DoF ``rbf-ftsmc-pp`` for ``seconds`` (60 by
default), twice:

- ``idle``: nothing else happens;
- ``loaded``: meanwhile, all bounded in count and time and on 127.0.0.1, 50 REST
  requests a second (``GET /sessions/{id}``), 3 WebSocket stream subscribers, and a
  viser server in this process updating the arm at 30 Hz.

The figures come from the control process itself (the whole run's lateness
histogram): ``lateness_p50_us``, ``lateness_p99_us``, ``lateness_max_us``,
``missed_deadlines``, ``cycles``, and ``seconds`` of wall time; ``sched`` (fifo |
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

__all__ = ["bench_runtime"]

PASSWORD = "bench admin password, long enough"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        exe = [sys.executable, "-m", "app.cli"]
        subprocess.run(
            [*exe, "admin", "create", "--username", "bench", "--password-stdin"],
            input=PASSWORD.encode(),
            env=self.env,
            check=True,
            capture_output=True,
        )
        self.log = open(data / "server.log", "ab")  # noqa: SIM115 - the child's stdout
        self.proc = subprocess.Popen(
            [*exe, "serve", "--host", "127.0.0.1", "--port", str(self.port)],
            env=self.env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{self.base}/readyz", timeout=1).status_code == 200:
                    break
            time.sleep(0.2)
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


def _run(server: _Server, seconds: float, loaded: bool) -> dict[str, Any]:
    sid = server.session(seconds)
    server.act(sid, "start")
    t0 = time.monotonic()
    stop = threading.Event()
    counts: dict[str, int] = {}
    if loaded:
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
