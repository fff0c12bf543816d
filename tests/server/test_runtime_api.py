"""The runtime in its own process, through the public API: one control process per
session however many starts race, STOP through the runtime's own listener, a
session's whole timeline, every therapy mode and the real-time clinical path.

Each test's app spawns a real runtime supervisor (``python -m app.runtime.supervisor``)
and real control processes. Waits are bounded; no assertion is about wall-clock time.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from app.server import Settings, create_app

from .conftest import Actor, add_user, token_headers, tolerant_settings
from .test_sessions import LONG, _act, _patient, _session, _telemetry, _wait


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    # the real-time test below is about the path, not the VM's scheduling
    return tolerant_settings(tmp_path, database_url)


def _control_processes(runtime_pid: int) -> list[int]:
    """The runtime's children that are control processes (multiprocessing spawn)."""
    out = []
    for task in Path(f"/proc/{runtime_pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            cmd = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ")
            if b"spawn_main" in cmd:
                out.append(int(child))
    return out


def _events(client, actor, sid, want: str, timeout: float = 30.0) -> list[dict]:
    """The session's timeline once it holds an event of kind ``want`` (ingested by the
    web side a moment after the runtime journalled it)."""
    deadline = time.monotonic() + timeout
    while True:
        r = client.get(f"/api/v1/sessions/{sid}/events", headers=actor.headers)
        assert r.status_code == 200, r.text
        events = r.json()["events"]
        if any(e["kind"] == want for e in events) or time.monotonic() > deadline:
            return events
        time.sleep(0.05)


def _telemetry_after(client, actor, sid, t: float, timeout: float = 30.0) -> list[dict]:
    """Telemetry rows later than ``t`` once the file has some (it is flushed every 0.5 s)."""
    deadline = time.monotonic() + timeout
    while True:
        rows = [r for r in _telemetry(client, actor, sid) if float(r["t_s"]) > t]
        if len(rows) >= 5 or time.monotonic() > deadline:
            return rows
        time.sleep(0.1)


def test_concurrent_starts_give_exactly_one_control_process(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), exercises=LONG)
    with cf.ThreadPoolExecutor(8) as pool:
        answers = list(
            pool.map(
                lambda _: client.post(f"/api/v1/sessions/{sid}/start", headers=alice.headers),
                range(8),
            )
        )
    codes = sorted(r.status_code for r in answers)
    assert set(codes) <= {200, 409} and 200 in codes, [r.text for r in answers]
    pids = {r.json()["control_pid"] for r in answers if r.status_code == 200}
    assert len(pids) == 1 and None not in pids
    rt = client.app.state.runtime
    assert _control_processes(rt.proc.pid) == list(pids)
    # and STOP reaches that one process. The answer waits 1 s for the latch; a loaded CI
    # run (a CPU hog beside the suite) latched later, so wait for it (bounded)
    _act(client, alice, sid, "estop")
    s = _wait(client, alice, sid, ("stopped",))
    assert s["control_pid"] in pids and s["latched"] is True


def test_stop_goes_to_the_runtimes_own_listener(client, team) -> None:
    alice, bob = team.alice, team.bob
    sid = _session(client, alice, _patient(client, alice), exercises=LONG)
    started = _act(client, alice, sid, "start")
    url = started["estop_url"]
    assert url.startswith("http://127.0.0.1:") and url.endswith(f"/estop/{sid}")
    assert not url.startswith(str(client.base_url))  # not this web server
    with httpx.Client(timeout=10) as http:
        assert http.post(url).status_code == 401  # no token
        assert http.post(url, content=json.dumps({"token": "x.y.z"})).status_code == 401
        sid2 = _session(client, alice, _patient(client, alice, code="P-002"))
        other = client.post(f"/api/v1/sessions/{sid2}/view-token", headers=alice.headers)
        assert other.status_code == 200, other.text
        tok = other.json()["token"]
        assert http.post(url, content=json.dumps({"token": tok})).status_code == 403
        own = client.post(f"/api/v1/sessions/{sid}/view-token", headers=alice.headers)
        assert own.status_code == 200
        assert _wait(client, alice, sid, ("running",))["state"] == "running"
        # any signed-in clinician may stop any session: bob stops alice's, as a
        # browser does (text/plain body: a CORS simple request, no preflight)
        bob_token = bob.headers["Authorization"].split()[1]
        r = http.post(
            url,
            content=json.dumps({"token": bob_token}),
            headers={"Content-Type": "text/plain", "Origin": "http://127.0.0.1:8000"},
        )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["state"] == "stopped" and body["latched"] and body["who"] == "bob"
    assert r.headers["access-control-allow-origin"] == "http://127.0.0.1:8000"
    assert "server" not in r.headers or "uvicorn" not in r.headers["server"].lower()
    events = _events(client, alice, sid, "estop")
    stop = [e for e in events if e["kind"] == "estop"]
    assert len(stop) == 1 and stop[0]["who"] == "bob" and stop[0]["from_state"] == "running"
    t_stop = stop[0]["session_t"]
    after = _telemetry_after(client, alice, sid, t_stop + 0.011)
    assert after and all(float(r[f"tau_J{j}_Nm"]) == 0.0 for r in after for j in range(1, 8))
    audit = client.get("/api/v1/audit?action=session.estop", headers=team.admin.headers)
    assert audit.status_code == 200, audit.text
    by_listener = [a for a in audit.json()["items"] if a["detail"].get("via") == "estop-listener"]
    assert [a["user_id"] for a in by_listener] == [bob.id]


def test_a_fault_stays_in_the_timeline_after_rearm_and_stop(client, team) -> None:
    alice = team.alice
    # no stiffness, no damping: gravity compensation only, so the arm stays where it is
    # while the reference moves on, and the band-violation fault must come
    sid = _session(
        client,
        alice,
        _patient(client, alice),
        exercises=LONG,
        controller="pd-gravity",
        gains={"kp": 0.0, "kd": 0.0},
    )
    _act(client, alice, sid, "start")
    faulted = _wait(client, alice, sid, ("faulted",), timeout=60)
    assert "tracking error" in faulted["fault"]
    assert _act(client, alice, sid, "rearm")["state"] == "armed"
    assert _act(client, alice, sid, "stop")["state"] == "stopped"
    events = _events(client, alice, sid, "stop")
    kinds = [e["kind"] for e in events]
    assert kinds[:4] == ["start", "fault", "rearm", "stop"], kinds
    assert "tracking error" in events[1]["reason"] and events[1]["who"] is None
    assert events[0]["who"] == "alice" and events[2]["who"] == "alice"
    s = client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json()
    assert s["state"] == "stopped" and s["fault"] is None  # nothing holds it now …
    assert "tracking error" in s["last_fault"]  # … but the fault is not forgotten


def test_a_fast_session_runs_below_the_runtimes_priority(client, team) -> None:
    """A simulation (fast clock) runs at the dashboard's priority, not the runtime's
    raised one, which real-time loops need (app.runtime.worker.batch_priority)."""
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), exercises=LONG)
    assert _act(client, alice, sid, "start")["state"] == "running"
    s = _wait(client, alice, sid, ("running",))
    stat = Path(f"/proc/{s['control_pid']}/stat").read_text()
    runtime_pid = int(stat.rsplit(")", 1)[1].split()[1])  # its parent: the runtime
    assert os.getpriority(os.PRIO_PROCESS, s["control_pid"]) >= 0
    assert os.getpriority(os.PRIO_PROCESS, runtime_pid) <= 0  # raised where it may be
    _act(client, alice, sid, "stop")


@pytest.mark.parametrize("mode", ["active", "assistive"])
def test_active_and_assistive_sessions_run_through_the_runtime(client, team, mode) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), exercises=LONG, mode=mode)
    assert _act(client, alice, sid, "start")["state"] == "running"
    s = _wait(client, alice, sid, ("running",))
    assert s["live"] and s["control_pid"]
    _act(client, alice, sid, "stop")
    assert _wait(client, alice, sid, ("stopped",))["fault"] is None
    assert [e["kind"] for e in _events(client, alice, sid, "stop")][-1] == "stop"


def test_a_real_time_session_on_the_simulated_arm(client, team) -> None:
    """The default clinical path: realtime clock, simulated plant, the proposed law."""
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), clock="realtime", exercises=LONG)
    assert _act(client, alice, sid, "start")["state"] == "running"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # until the loop has run a second of session time
        s = client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json()
        assert s["state"] == "running", s["fault"]
        if (s["loop_health"] or {}).get("cycles", 0) >= 1000:
            break
        time.sleep(0.1)
    health = s["loop_health"]
    assert health["cycles"] >= 1000 and health["period_ms"] == 1.0
    assert _act(client, alice, sid, "stop")["state"] == "stopped"
    rows = _telemetry(client, alice, sid)
    running = [r for r in rows if r["state"] == "running"]
    assert len(running) >= 100  # 100 Hz in the file: at least a second of the exercise


def test_a_real_time_session_past_the_capacity_is_a_503_naming_the_running_one(
    tmp_path, database_url: str
) -> None:
    """``EXOREHAB_MAX_REALTIME_SESSIONS`` (app.runtime.cpu): one more real-time session
    than the control computer runs at once is refused before its process starts; a
    faster-than-real-time simulation is not counted; a stop makes room."""
    app = create_app(tolerant_settings(tmp_path, database_url, max_realtime_sessions="1"))
    with TestClient(app) as client:
        uid = add_user(app, "carol", "therapist")
        carol = Actor(uid, "carol", token_headers(app, uid))
        pid = _patient(client, carol)
        first, second = (
            _session(client, carol, pid, clock="realtime", exercises=LONG) for _ in range(2)
        )
        fast = _session(client, carol, pid, exercises=LONG)
        assert _act(client, carol, first, "start")["state"] == "running"
        refused = _act(client, carol, second, "start", code=503)["detail"]
        assert f"already runs 1 real-time session (sessions {first})" in refused
        assert (
            client.get(f"/api/v1/sessions/{second}", headers=carol.headers).json()["state"]
            == "idle"
        )
        assert _act(client, carol, fast, "start")["state"] in ("running", "completed")
        assert _act(client, carol, first, "stop")["state"] == "stopped"
        assert _act(client, carol, second, "start")["state"] == "running"
        # the first one is braked now: re-arming it would make two
        refused = _act(client, carol, first, "rearm", code=503)["detail"]
        assert f"(sessions {second})" in refused
        assert _act(client, carol, second, "stop")["state"] == "stopped"
