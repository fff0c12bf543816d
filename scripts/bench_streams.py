"""The live stream's cost in the web process: its CPU and ``/healthz`` with N streams.

Starts a real ``exorehab serve`` (``app.bench_runtime.launch_serve``), starts one
real-time passive session on the simulated arm, opens ``--streams`` WebSocket streams
on it (``app.bench_soak._streams``, in a child process), and over ``--seconds`` after
a warm-up measures the web process's CPU (``/proc/<pid>/stat``, % of one core), the
latency of ``GET /healthz`` (one request every 100 ms) and the messages the clients
received; and, over the clients' whole run, the web process's CPU time per message
received (the figure a loaded machine bends least). Prints one JSON object, with the
machine's load average.

    .venv/bin/python scripts/bench_streams.py --streams 200 --seconds 20

Run it from another tree (``PYTHONPATH=/tmp/h3-base``, cwd there) to compare commits.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

import httpx

from app.bench_runtime import launch_serve
from app.bench_soak import _streams

PASSWORD = "bench-streams-password-1"


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pct(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return round(xs[min(len(xs) - 1, int(p * len(xs)))], 1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--streams", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=8.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp)
        env = {k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_")}
        cap = str(a.streams + 16)
        env.update(
            EXOREHAB_DATA_DIR=str(data),
            EXOREHAB_ENV="development",
            EXOREHAB_MAX_STREAMS_PER_USER=cap,
            EXOREHAB_MAX_STREAMS=cap,
        )
        proc, port, log = launch_serve(data, env, PASSWORD)
        base = f"http://127.0.0.1:{port}"
        try:
            with httpx.Client(base_url=base, timeout=60) as c:
                r = c.post("/api/v1/auth/token", data={"username": "bench", "password": PASSWORD})
                token = r.json()["access_token"]
                c.headers["Authorization"] = f"Bearer {token}"
                body = {
                    "code": "STREAMS",
                    "height_m": 1.75,
                    "mass_kg": 75,
                    "arm_side": "right",
                    "mas_level": 0,
                }
                pid = c.post("/api/v1/patients", json=body).raise_for_status().json()["id"]
                reps = int((a.warmup + a.seconds) / 9.0) + 3  # elbow flexion: ~9 s a cycle
                plan = [{"exercise_id": "elbow-flexion", "repetitions": reps}]
                s = c.post(
                    "/api/v1/sessions",
                    json={"patient_id": pid, "exercises": plan, "clock": "realtime"},
                ).json()["id"]
                c.post(f"/api/v1/sessions/{s}/start").raise_for_status()
                ctx = mp.get_context("spawn")
                stop, out = ctx.Event(), ctx.Queue()
                total = a.warmup + a.seconds + 30
                args = (port, token, [s], a.streams, total, stop, out)
                clients = ctx.Process(target=_streams, args=args, daemon=True)
                cpu_all = _cpu_s(proc.pid)
                clients.start()
                time.sleep(a.warmup)
                lat: list[float] = []
                cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
                while time.monotonic() - t0 < a.seconds:
                    q0 = time.perf_counter()
                    c.get("/healthz").raise_for_status()
                    lat.append((time.perf_counter() - q0) * 1e3)
                    time.sleep(max(0.0, 0.1 - (time.perf_counter() - q0)))
                cpu = (_cpu_s(proc.pid) - cpu0) / (time.monotonic() - t0) * 100
                state = c.get(f"/api/v1/sessions/{s}").json()
                stop.set()
                counts = out.get(timeout=60)
                cpu_all = _cpu_s(proc.pid) - cpu_all  # over the clients' whole run
                clients.join(10)
                print(
                    json.dumps(
                        {
                            "streams": a.streams,
                            "seconds": a.seconds,
                            "web_cpu_pct": round(cpu, 1),
                            "healthz_ms": {
                                "n": len(lat),
                                "p50": _pct(lat, 0.5),
                                "p99": _pct(lat, 0.99),
                                "max": round(max(lat), 1),
                            },
                            "clients": counts,
                            # the web process's CPU per message the clients received: the
                            # figure least bent by a shared machine's load
                            "web_cpu_us_per_message": round(
                                cpu_all / max(1, counts["messages"]) * 1e6, 1
                            ),
                            "session": {"state": state["state"], "fault": state["fault"]},
                            "loadavg": os.getloadavg(),
                        }
                    )
                )
        finally:
            proc.terminate()  # the server this script started, by its handle
            proc.wait(30)
            log.close()


if __name__ == "__main__":
    main()
