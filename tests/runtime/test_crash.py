"""Kill the server with SIGKILL mid-session: the loop stops, and nothing moves after.

A real ``exorehab serve`` process on 127.0.0.1 (a free port), its own data directory;
requests through HTTP. Every wait is bounded.
"""

from __future__ import annotations

import csv
import io
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

EXE = [sys.executable, "-m", "app.cli"]
PASSWORD = "a long enough admin password"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _alive(pid: int) -> bool:
    """Running (a zombie — exited, not yet reaped by its new parent — is not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _serve(env: dict[str, str], port: int, log: Path) -> subprocess.Popen[bytes]:
    out = open(log, "ab")  # noqa: SIM115 - handed to the child
    proc = subprocess.Popen(
        [*EXE, "serve", "--host", "127.0.0.1", "--port", str(port)],
        env=env,
        stdout=out,
        stderr=subprocess.STDOUT,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        assert proc.poll() is None, log.read_text()[-2000:]
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("server did not become ready: " + log.read_text()[-2000:])


@pytest.fixture
def env(tmp_path: Path) -> dict[str, str]:
    e = {k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_")}
    e.update(EXOREHAB_DATA_DIR=str(tmp_path / "data"), EXOREHAB_ENV="development")
    r = subprocess.run(
        [*EXE, "admin", "create", "--username", "admin", "--password-stdin"],
        input=PASSWORD.encode(),
        env=e,
        capture_output=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr.decode()
    return e


def test_sigkill_mid_session_aborts_it_and_keeps_its_telemetry(env, tmp_path) -> None:
    port = _free_port()
    base = f"http://127.0.0.1:{port}/api/v1"
    log = tmp_path / "server.log"
    server = _serve(env, port, log)
    try:
        tok = httpx.post(
            f"{base}/auth/token", data={"username": "admin", "password": PASSWORD}, timeout=10
        ).json()["access_token"]
        h = {"Authorization": f"Bearer {tok}"}
        pid = httpx.post(
            f"{base}/patients",
            headers=h,
            timeout=10,
            json={
                "code": "P-CRASH",
                "height_m": 1.75,
                "mass_kg": 75,
                "arm_side": "right",
                "mas_level": 0,
            },
        ).json()["id"]
        sid = httpx.post(
            f"{base}/sessions",
            headers=h,
            timeout=30,
            json={
                "patient_id": pid,
                "exercises": [{"exercise_id": "elbow-flexion", "repetitions": 10}],
                # the same loop, unpaced: no wall-clock deadline for a loaded machine to miss
                "clock": "fast",
            },
        ).json()["id"]
        started = httpx.post(f"{base}/sessions/{sid}/start", headers=h, timeout=90).json()
        assert started["state"] == "running", started
        worker = started["control_pid"]
        time.sleep(1.5)
        s = httpx.get(f"{base}/sessions/{sid}", headers=h, timeout=10).json()
        assert s["state"] == "running", s["fault"]
        server.send_signal(signal.SIGKILL)
        server.wait(10)
        t_kill = time.monotonic()
        while _alive(worker) and time.monotonic() - t_kill < 5:
            time.sleep(0.01)
        gone_after = time.monotonic() - t_kill
        assert not _alive(worker), "the control process outlived its server"
        assert gone_after < 1.0  # pipe broken → torque off → exit, at once

        server = _serve(env, port, log)
        s = httpx.get(f"{base}/sessions/{sid}", headers=h, timeout=10).json()
        assert s["state"] == "aborted" and not s["live"]
        assert "server stopped while the session was running" in s["fault"]
        r = httpx.get(f"{base}/sessions/{sid}/telemetry", headers=h, timeout=30)
        rows = list(csv.DictReader(io.StringIO(r.text)))
        running = [float(x["t"]) for x in rows if x["state"] == "running"]
        assert running and running[-1] > 1.0  # up to the last flush (≤ 1 s lost)
        assert (
            httpx.post(f"{base}/sessions/{sid}/start", headers=h, timeout=10).status_code == 409
        )  # nothing moves by itself
        armed = httpx.post(f"{base}/sessions/{sid}/rearm", headers=h, timeout=90).json()
        assert armed["state"] == "armed" and armed["live"]
        q_last = s["loop_health"]["q"]
        time.sleep(0.3)
        again = httpx.get(f"{base}/sessions/{sid}", headers=h, timeout=10).json()
        assert again["state"] == "armed"  # re-armed, still not moving
        assert (
            again["loop_health"]["q"] is None
            or max(abs(a - b) for a, b in zip(again["loop_health"]["q"], q_last, strict=True))
            < 1e-6
        )
        assert (
            httpx.post(f"{base}/sessions/{sid}/stop", headers=h, timeout=30).json()["state"]
            == "stopped"
        )
    finally:
        if server.poll() is None:
            server.send_signal(signal.SIGTERM)
            try:
                server.wait(15)
            except subprocess.TimeoutExpired:
                server.kill()
