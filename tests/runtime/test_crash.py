"""The three processes of a session, killed and stalled mid-session.

- the web server stalls (SIGSTOP) for less than ``EXOREHAB_WEB_TIMEOUT_S``: nothing
  faults; for longer: the runtime makes a protective stop and says why;
- the web server dies (SIGKILL): the runtime makes a protective stop, then exits,
  and its control process with it; after a restart the session shows the fault;
- the runtime dies (SIGKILL): its control process turns torque off and exits at once;
  the web server marks the session ``aborted`` and starts a new runtime.

A real ``exorehab serve`` on 127.0.0.1 (a free port), its own data directory; requests
through HTTP. Every wait is bounded; the bounds are for a loaded machine (how fast
these reactions are is measured in ``exorehab bench``, not asserted here).
"""

from __future__ import annotations

import contextlib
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

from app.runtime.child import pid_alive

EXE = [sys.executable, "-m", "app.cli"]
PASSWORD = "a long enough admin password"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
    e.update(
        EXOREHAB_DATA_DIR=str(tmp_path / "data"),
        EXOREHAB_ENV="development",
        EXOREHAB_WEB_TIMEOUT_S="2",
        # a hung runtime is not what these tests do (a dead one breaks the pipe: at once);
        # the 0.5 s default was starved under load (its logic: test_worker_policy.py)
        EXOREHAB_HEARTBEAT_TIMEOUT_S="5",
    )
    r = subprocess.run(
        [*EXE, "admin", "create", "--username", "admin", "--password-stdin"],
        input=PASSWORD.encode(),
        env=e,
        capture_output=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr.decode()
    return e


def _children(pid: int) -> list[int]:
    out: list[int] = []
    with contextlib.suppress(FileNotFoundError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _runtime_pid(server_pid: int) -> int:
    for child in _children(server_pid):
        if b"app.runtime.supervisor" in Path(f"/proc/{child}/cmdline").read_bytes():
            return child
    raise AssertionError("no runtime supervisor under the server")


def _wait_gone(pid: int, timeout: float) -> float:
    t0 = time.monotonic()
    while pid_alive(pid) and time.monotonic() - t0 < timeout:
        time.sleep(0.01)
    return time.monotonic() - t0


class Api:
    def __init__(self, port: int) -> None:
        self.base = f"http://127.0.0.1:{port}/api/v1"
        tok = httpx.post(
            f"{self.base}/auth/token", data={"username": "admin", "password": PASSWORD}, timeout=30
        ).json()["access_token"]
        self.h = {"Authorization": f"Bearer {tok}"}

    def get(self, path: str) -> dict:
        return httpx.get(f"{self.base}{path}", headers=self.h, timeout=30).json()

    def post(self, path: str, **kw) -> httpx.Response:
        return httpx.post(f"{self.base}{path}", headers=self.h, timeout=120, **kw)

    def running_session(self, code: str) -> dict:
        pid = self.post(
            "/patients",
            json={
                "code": code,
                "height_m": 1.75,
                "mass_kg": 75,
                "arm_side": "right",
                "mas_level": 0,
            },
        ).json()["id"]
        sid = self.post(
            "/sessions",
            json={
                "patient_id": pid,
                "exercises": [{"exercise_id": "elbow-flexion", "repetitions": 10}],
                # the same loop, unpaced: no wall-clock deadline for a loaded machine to miss
                "clock": "fast",
            },
        ).json()["id"]
        started = self.post(f"/sessions/{sid}/start").json()
        assert started["state"] == "running", started
        return started

    def wait_state(self, sid: int, states: tuple[str, ...], timeout: float = 30) -> dict:
        end = time.monotonic() + timeout
        while True:
            s = self.get(f"/sessions/{sid}")
            if s["state"] in states or time.monotonic() > end:
                return s
            time.sleep(0.1)


@pytest.fixture
def server(env, tmp_path):
    port = _free_port()
    log = tmp_path / "server.log"
    procs = [_serve(env, port, log)]
    yield port, log, procs
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)  # by its PID: only the processes we started
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_web_stall_shorter_than_the_timeout_faults_nothing_a_longer_one_stops(server):
    port, _log, procs = server
    web = procs[0]
    api = Api(port)
    s = api.running_session("P-STALL")
    sid = s["id"]
    web.send_signal(signal.SIGSTOP)  # the whole web process: event loop, threads, all
    time.sleep(1.0)  # half the 2 s timeout
    web.send_signal(signal.SIGCONT)
    time.sleep(0.5)
    after = api.get(f"/sessions/{sid}")
    assert after["state"] == "running", after["fault"]
    web.send_signal(signal.SIGSTOP)
    time.sleep(4.0)  # twice the timeout
    web.send_signal(signal.SIGCONT)
    done = api.wait_state(sid, ("faulted",))
    assert done["state"] == "faulted", done
    assert "dashboard server did not answer" in done["fault"], done["fault"]
    assert "protective stop" in done["fault"]
    events = api.get(f"/sessions/{sid}/events")["events"]
    assert [e["kind"] for e in events][-1] == "fault"


def test_web_server_killed_mid_session_the_runtime_stops_it_and_says_why(server, env):
    port, log, procs = server
    api = Api(port)
    s = api.running_session("P-CRASH")
    sid, worker = s["id"], s["control_pid"]
    runtime = _runtime_pid(procs[0].pid)
    time.sleep(1.0)
    assert api.get(f"/sessions/{sid}")["state"] == "running"
    procs[0].send_signal(signal.SIGKILL)
    procs[0].wait(10)
    # a protective stop (a 0.3 s hold, then torque off), then the runtime ends, and the
    # control process with it
    assert _wait_gone(worker, 30) < 30, "the control process outlived the runtime"
    assert _wait_gone(runtime, 30) < 30, "the runtime outlived its web server"

    procs.append(_serve(env, port, log))
    api = Api(port)
    s = api.get(f"/sessions/{sid}")
    assert s["state"] == "faulted" and not s["live"], s
    assert "dashboard server" in s["fault"] and "protective stop" in s["fault"]
    kinds = [e["kind"] for e in api.get(f"/sessions/{sid}/events")["events"]]
    assert kinds[-2:] == ["start", "fault"] or kinds[-1] == "fault", kinds
    r = httpx.get(f"{api.base}/sessions/{sid}/telemetry", headers=api.h, timeout=30)
    rows = list(csv.DictReader(io.StringIO(r.text)))
    running = [float(x["t_s"]) for x in rows if x["state"] == "running"]
    assert running and running[-1] > 0.5  # the record up to the stop is kept
    faulted = [x for x in rows if x["state"] == "faulted"]
    assert faulted and all(float(x[f"tau_J{j}_Nm"]) == 0.0 for x in faulted for j in range(1, 8))
    assert api.post(f"/sessions/{sid}/start").status_code == 409  # nothing moves by itself
    armed = api.post(f"/sessions/{sid}/rearm").json()
    assert armed["state"] == "armed" and armed["live"]
    assert api.post(f"/sessions/{sid}/stop").json()["state"] == "stopped"


def test_runtime_killed_mid_session_the_loop_stops_and_a_new_runtime_serves(server):
    port, _log, procs = server
    api = Api(port)
    s = api.running_session("P-RT")
    sid, worker = s["id"], s["control_pid"]
    runtime = _runtime_pid(procs[0].pid)
    os.kill(runtime, signal.SIGKILL)
    # pipe broken → torque off → exit, at once (measured in the note, not asserted)
    assert _wait_gone(worker, 10) < 10, "the control process outlived its runtime"
    s = api.wait_state(sid, ("aborted",))
    assert s["state"] == "aborted" and not s["live"], s
    assert "control runtime ended" in s["fault"]
    end = time.monotonic() + 60
    while time.monotonic() < end:  # the server starts a new runtime and says it is ready
        ready = httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=10)
        if ready.status_code == 200:
            break
        time.sleep(0.1)
    assert ready.status_code == 200, ready.text
    assert _runtime_pid_or_none(procs[0].pid) not in (None, runtime)  # a new one
    rearmed = api.post(f"/sessions/{sid}/rearm")
    assert rearmed.status_code == 200 and rearmed.json()["state"] == "armed", rearmed.text
    assert api.post(f"/sessions/{sid}/stop").json()["state"] == "stopped"


def _runtime_pid_or_none(server_pid: int) -> int | None:
    try:
        return _runtime_pid(server_pid)
    except AssertionError:
        return None
