"""The 3D views in their own process (``app.viewer.process``, issue 10 §4): what each
process loads, the views through it, and the viewer process killed under a running
session. Every wait is bounded and generous (a loaded machine); nothing here times a
reaction (``exorehab bench --only viewer`` measures what the web process gains)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import websockets.sync.client as wsc
from websockets.exceptions import ConnectionClosed

from app.runtime.protocol import VERSION, LineReader, connect, encode
from app.viewer.client import subprotocol
from app.viewer.remote import LOST_REASON

from .conftest import decode
from .test_relay import _collect, _names, _pose_updates, _token

ROOT = Path(__file__).resolve().parents[2]
MANY = [{"exercise_id": "elbow-flexion", "repetitions": 100, "speed": 1.0}]
WEB = {"fastapi", "starlette", "uvicorn", "sqlalchemy", "alembic", "psycopg", "pydantic"}


def test_the_viewer_process_loads_no_web_framework_or_database() -> None:
    code = (
        "import sys, app.viewer.process\n"
        f"web = {sorted(WEB)!r}\n"
        "mods = {m.split('.')[0] for m in sys.modules}\n"
        "print(sorted(mods & set(web)), sorted(m for m in sys.modules"
        " if m.startswith('app.server')), 'viser' in mods)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[] [] True"  # viser it does load: its views are here


# A web process (the app's lifespan, a real relay through the 3D view's own app) with
# one preview watched: it loaded no viser and runs no viser thread; the viewer process does.
WEB_PROCESS = """
import json, sys, tempfile, threading
from pathlib import Path
from fastapi.testclient import TestClient
from app.server import Settings, create_app
from app.viewer.client import subprotocol
from tests.server.conftest import add_user, token_headers

d = Path(tempfile.mkdtemp())
app = create_app(Settings(data_dir=d / "data", database_url=f"sqlite:///{d}/db.sqlite"))
with TestClient(app), TestClient(app.state.viewer_app) as viewer:
    token = token_headers(app, add_user(app, "alice", "therapist"))["Authorization"][7:]
    url = f"/api/v1/exercises/elbow-flexion/viser?token={token}"
    with viewer.websocket_connect(url, subprotocols=[subprotocol()]) as ws:
        first = ws.receive_bytes()
        print(json.dumps({
            "frame": len(first),
            "viser": sorted(m for m in sys.modules if m.split(".")[0] == "viser"),
            "hub": sorted(m for m in sys.modules if m in ("app.viewer.hub", "app.viewer.scene")),
            "threads": sorted(t.name for t in threading.enumerate()),
            "viewer_pid": app.state.viewer.pid,
            "views": sorted(app.state.viewer.views()),
        }))
"""


def test_the_web_process_loads_no_viser_and_runs_no_view_thread() -> None:
    out = subprocess.run(
        [sys.executable, "-c", WEB_PROCESS], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["frame"] > 0  # the preview was relayed ...
    assert got["views"] == ["exercise-elbow-flexion"]  # ... from the viewer process's view
    assert isinstance(got["viewer_pid"], int) and got["viewer_pid"] != os.getpid()
    assert got["viser"] == [] and got["hub"] == []
    assert not [t for t in got["threads"] if t.startswith(("viewer-exercise", "viewer-session"))]


def _session(http, actor) -> int:
    from ..server.conftest import patient_body

    r = http.post("/api/v1/patients", json=patient_body(), headers=actor.headers)
    assert r.status_code == 201, r.text
    body = {"patient_id": r.json()["id"], "mode": "passive", "exercises": MANY, "clock": "fast"}
    r = http.post("/api/v1/sessions", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    sid = int(r.json()["id"])
    r = http.post(f"/api/v1/sessions/{sid}/start", headers=actor.headers)
    assert r.status_code == 200 and r.json()["state"] == "running", r.text
    return sid


def _wait(cond, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert cond()


def _faults(http, sid: int, actor) -> list[dict]:
    r = http.get(f"/api/v1/sessions/{sid}/events", headers=actor.headers)
    assert r.status_code == 200, r.text
    events = r.json()["events"]
    return [e for e in events if e["kind"] in ("fault", "estop", "stop", "abort")]


def test_killing_the_viewer_process_leaves_the_session_running_and_a_new_view_works(
    client, live, team
) -> None:
    sid = _session(client, team.alice)
    viewer = client.app.state.viewer
    url = f"ws://{live}/api/v1/sessions/{sid}/viser?token={_token(team.alice)}"
    with wsc.connect(url, subprotocols=[subprotocol()], max_size=2**26, open_timeout=60) as ws:
        got: list[dict] = []
        deadline = time.monotonic() + 60
        while len(_pose_updates(got)) < 3 and time.monotonic() < deadline:
            got += decode(ws.recv(timeout=60))  # type: ignore[arg-type]
        assert len(_pose_updates(got)) >= 3  # the session's frames reach the view
        old = viewer.pid
        assert isinstance(old, int)
        os.kill(old, signal.SIGKILL)  # the process this test's app started, by its PID
        with pytest.raises(ConnectionClosed) as closed:
            for _ in range(10_000):  # what was in flight, then the close
                ws.recv(timeout=60)
    assert closed.value.rcvd is not None
    assert (closed.value.rcvd.code, closed.value.rcvd.reason) == (1011, LOST_REASON)
    # the session never noticed: still running, nothing stopped or faulted it
    state = client.get(f"/api/v1/sessions/{sid}", headers=team.alice.headers).json()["state"]
    assert state == "running"
    assert _faults(client, sid, team.alice) == []
    # the web server started a new viewer process, and a new view works
    _wait(lambda: viewer.pid is not None and viewer.pid != old)
    msgs = _collect(url, lambda ms: "/ghost/sphere" in _names(ms) and len(_pose_updates(ms)) >= 5)
    assert len(_pose_updates(msgs)) >= 5
    assert viewer.spawns == 2
    state = client.get(f"/api/v1/sessions/{sid}", headers=team.alice.headers).json()["state"]
    assert state == "running" and _faults(client, sid, team.alice) == []
    client.post(f"/api/v1/sessions/{sid}/stop", headers=team.alice.headers)


def test_an_observer_of_the_runtime_may_read_but_never_act_and_stops_nothing_by_leaving(
    client, team
) -> None:
    """The viewer process's role at the runtime (``app.runtime.protocol``)."""
    sid = _session(client, team.alice)
    address, key = client.app.state.runtime.endpoint
    sock = connect(address, 30)
    sock.settimeout(60)
    lines = LineReader(sock)
    sock.sendall(encode({"op": "hello", "v": VERSION, "key": key, "role": "observer"}))
    assert lines.read()["ok"] is True
    sock.sendall(encode({"op": "command", "id": 7, "session": sid, "action": "stop"}))
    sock.sendall(encode({"op": "sessions", "id": 8}))
    answers: dict[int, dict] = {}
    seen_frames = False
    for _ in range(10_000):  # events and the two answers, bounded
        msg = lines.read()
        assert msg is not None
        if "re" in msg:
            answers[msg["re"]] = msg
        seen_frames |= msg.get("ev") == "frames" and msg.get("session") == sid
        if len(answers) == 2 and seen_frames:
            break
    assert answers[7]["ok"] is False and answers[7]["code"] == "forbidden"
    assert answers[8]["ok"] is True and answers[8]["sessions"][str(sid)]["live"] is True
    assert seen_frames  # an observer is sent the session's frames
    sock.close()  # the observer leaves: nothing happens to the session
    state = client.get(f"/api/v1/sessions/{sid}", headers=team.alice.headers).json()["state"]
    assert state == "running" and _faults(client, sid, team.alice) == []
    client.post(f"/api/v1/sessions/{sid}/stop", headers=team.alice.headers)
