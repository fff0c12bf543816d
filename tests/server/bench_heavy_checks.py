# ruff: noqa  (a measurement script, kept as it was run)
"""The web process while one 2000-waypoint, 600 s custom exercise is validated: its own CPU
per POST (GIL time taken from the event loop) and /healthz latency during it.

usage: .venv/bin/python tests/server/bench_heavy_checks.py WORKERS  (0: inline; 1: a worker)
(not a test: figures are measured and reported, see app.server.workers)."""

import socket
import sys
import tempfile
import threading
import time

import httpx
import numpy as np
import uvicorn

from app.server import Settings, create_app
from app.server.models import User
from app.server.security import create_access_token, hash_password


def main():
    workers_n = int(sys.argv[1])
    tmp = tempfile.mkdtemp()
    settings = Settings(data_dir=tmp, worker_processes=workers_n)
    app = create_app(settings, runtime=None)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    with app.state.sessionmaker() as db:
        u = User(
            username="m",
            password_hash=hash_password("correct horse battery staple"),
            role="therapist",
            active=True,
        )
        db.add(u)
        db.commit()
        token = create_access_token(u, settings)
    n, dur = 2000, 600.0
    t = np.linspace(0, dur, n)
    q = np.zeros((n, 7))
    q[:, 3] = 90 - 20 * np.sin(np.pi * t / dur) ** 2
    q[:, 0] = 10 * np.sin(2 * np.pi * t / dur)
    body = {
        "name": "m",
        "units": "deg",
        "waypoints": [{"t": float(a), "q": [float(x) for x in r]} for a, r in zip(t, q)],
    }
    base = f"http://127.0.0.1:{port}"
    h = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=base, timeout=60) as c:
        if (
            workers_n
        ):  # warm the worker (spawn + imports) first, as the lifespan does in the background
            time.sleep(3)
        for _ in range(20):
            c.get("/healthz")
        idle = []
        for _ in range(100):
            t0 = time.perf_counter()
            c.get("/healthz")
            idle.append(time.perf_counter() - t0)
            time.sleep(0.01)
        for rep in range(3):
            c0 = time.process_time()
            w0 = time.perf_counter()
            r = c.post("/api/v1/exercises", json=body, headers=h)
            print(
                f"workers={workers_n} cpu of the web process for one POST ({r.status_code}): {1e3 * (time.process_time() - c0):.0f} ms cpu in {1e3 * (time.perf_counter() - w0):.0f} ms wall",
                flush=True,
            )
        for rep in range(3):
            done = threading.Event()
            res = {}

            def post():
                with httpx.Client(base_url=base, timeout=60) as c2:
                    t0 = time.perf_counter()
                    r = c2.post("/api/v1/exercises", json=body, headers=h)
                    res["s"] = r.status_code
                    res["dt"] = time.perf_counter() - t0
                done.set()

            th = threading.Thread(target=post)
            th.start()
            lat = []
            for _ in range(2000):  # bounded
                if done.is_set():
                    break
                t0 = time.perf_counter()
                c.get("/healthz")
                lat.append(time.perf_counter() - t0)
                time.sleep(0.01)
            th.join()
            lat = np.array(lat) * 1e3
            print(
                f"workers={workers_n} run {rep}: POST {res['s']} in {res['dt'] * 1e3:.0f} ms; /healthz during it: n={lat.size} p50={np.percentile(lat, 50):.1f} p99={np.percentile(lat, 99):.1f} max={lat.max():.1f} ms (idle p50={np.percentile(np.array(idle) * 1e3, 50):.1f} max={max(idle) * 1e3:.1f} ms)",
                flush=True,
            )
    server.should_exit = True


if __name__ == "__main__":
    main()
