"""``exorehab bench --only viewer``, part 2: the web server's ``/healthz`` latency with
16 open 3D views (:func:`bench_healthz_with_views`).

A real ``exorehab serve`` on 127.0.0.1 (its own data directory, a free port;
``EXOREHAB_MAX_VIEWS=16``, ``EXOREHAB_MAX_VIEWS_PER_USER=16``) answers ``/healthz``
sequentially, ``requests`` times at ``rate_hz``, twice:

- ``no_views``: nothing else happens;
- ``views_16``: meanwhile 16 exercise previews (16 viser servers drawing at ~30 Hz) are
  watched, each by one WebSocket client of this process reading every frame through the
  3D view's own listener (``WS /api/v1/exercises/{id}/viser``), as a browser would.

It reports, per phase, ``p50_ms``, ``p99_ms`` and ``max_ms`` of the ``/healthz``
round trip and ``web_cpu_pct``, the CPU the web process (``exorehab serve`` itself, not
its child processes) used meanwhile, in % of one core (less sensitive to what else runs
on the machine than the latencies), and for the second phase ``views_open`` (views
that sent a first frame) and ``frames_per_s`` (frames all the clients received).
Issue 10 measured that 16 views in the web process slowed the whole server; with the
views in the viewer process (``app.viewer.process``) the web process only relays bytes.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from .bench_runtime import PASSWORD, launch_serve

__all__ = ["bench_healthz_with_views"]

VIEWS = 16


def _cpu_s(pid: int) -> float:
    """CPU time [s] (user + system) the process ``pid`` used so far (its threads, not
    its children)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _latencies(base: str, requests: int, rate_hz: float, pid: int) -> dict[str, float]:
    """``requests`` sequential ``GET /healthz`` round trips, and the web process's CPU
    use meanwhile (``web_cpu_pct``: % of one core)."""
    times: list[float] = []
    cpu0, start = _cpu_s(pid), time.monotonic()
    with httpx.Client(timeout=30) as c:
        for _ in range(requests):
            t0 = time.perf_counter()
            c.get(f"{base}/healthz").raise_for_status()
            dt = time.perf_counter() - t0
            times.append(dt)
            time.sleep(max(0.0, 1.0 / rate_hz - dt))
    cpu = (_cpu_s(pid) - cpu0) / (time.monotonic() - start)
    ms = np.asarray(times) * 1e3
    return {
        "web_cpu_pct": round(100 * cpu, 1),
        "p50_ms": round(float(np.percentile(ms, 50)), 2),
        "p99_ms": round(float(np.percentile(ms, 99)), 2),
        "max_ms": round(float(ms.max()), 2),
    }


def _exercises(base: str, h: dict[str, str], n: int) -> list[str]:
    """``n`` exercise ids: the built-ins, then custom ones made for the bench."""
    ids = [e["id"] for e in httpx.get(f"{base}/api/v1/exercises", headers=h).json()["items"]]
    k = 0
    while len(ids) < n:
        body = {
            "name": f"bench reach {k}",
            "units": "deg",
            "waypoints": [
                {"t": 0, "q": [0, 0, 0, 90, 0, 0, 0]},
                {"t": 3 + k % 5, "q": [10 + k, 30, 0, 60, 0, 0, 0]},
            ],
        }
        r = httpx.post(f"{base}/api/v1/exercises", json=body, headers=h, timeout=30)
        r.raise_for_status()
        ids.append(r.json()["id"])
        k += 1
    return ids[:n]


class _Watchers:
    """``urls`` watched by one asyncio thread, every frame read; bounded by ``stop``."""

    def __init__(self, urls: list[str], protocol: str) -> None:
        self.urls, self.protocol = urls, protocol
        self.opened = 0
        self.frames = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self.thread.start()

    async def _one(self, url: str) -> None:
        import websockets

        protocols: Any = [self.protocol]  # a websockets Subprotocol (a str)
        async with websockets.connect(
            url, subprotocols=protocols, max_size=2**26, open_timeout=60
        ) as ws:
            await asyncio.wait_for(ws.recv(), 60)
            self.opened += 1
            while not self.stop.is_set():
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(ws.recv(), 1.0)
                    self.frames += 1

    async def _main(self) -> None:
        await asyncio.gather(*(self._one(u) for u in self.urls), return_exceptions=True)

    def wait_open(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while self.opened < len(self.urls) and time.monotonic() < deadline:
            time.sleep(0.1)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(30)


def bench_healthz_with_views(requests: int = 400, rate_hz: float = 20.0) -> dict[str, Any]:
    """``/healthz`` latency without and with 16 watched 3D views (see the module)."""
    from importlib.metadata import version

    protocol = f"viser-v{version('viser')}"  # app.viewer.client.subprotocol, without viser
    with tempfile.TemporaryDirectory() as d:
        data = Path(d)
        env = {k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_")}
        env.update(
            EXOREHAB_DATA_DIR=str(data),
            EXOREHAB_ENV="development",
            EXOREHAB_MAX_VIEWS=str(VIEWS),
            EXOREHAB_MAX_VIEWS_PER_USER=str(VIEWS),
        )
        proc, port, log = launch_serve(data, env, PASSWORD, 90.0)
        try:
            base = f"http://127.0.0.1:{port}"
            tok = httpx.post(
                f"{base}/api/v1/auth/token",
                data={"username": "bench", "password": PASSWORD},
                timeout=30,
            ).json()["access_token"]
            h = {"Authorization": f"Bearer {tok}"}
            ids = _exercises(base, h, VIEWS)
            r = httpx.post(f"{base}/api/v1/exercises/{ids[0]}/view-token", headers=h, timeout=60)
            r.raise_for_status()
            viewer = r.json()["viewer_url"].replace("http://", "ws://")
            no_views = _latencies(base, requests, rate_hz, proc.pid)
            watchers = _Watchers(
                [f"{viewer}/api/v1/exercises/{i}/viser?token={tok}" for i in ids], protocol
            )
            try:
                watchers.wait_open(120)
                f0, t0 = watchers.frames, time.monotonic()
                views = _latencies(base, requests, rate_hz, proc.pid)
                fps = (watchers.frames - f0) / (time.monotonic() - t0)
                views.update(views_open=watchers.opened, frames_per_s=round(fps, 1))
            finally:
                watchers.close()
            return {"healthz": {"no_views": no_views, "views_16": views}}
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
            log.close()
