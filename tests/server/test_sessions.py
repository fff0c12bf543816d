"""Sessions through the REST API and the WebSocket, on the simulated plant.

Each started session runs a real control process (spawned, 1 kHz loop, the safety
layer) and the real supervisor; the ``fast`` clock runs the same loop unpaced.
"""

from __future__ import annotations

import csv
import io
import math
import time

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from app.runtime.manager import ACTIONS, LiveSession
from app.server.models import TherapySession
from control.references import PAUSE_RAMP_S

from .conftest import patient_body

ELBOW = [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}]
# ~90 s of exercise: with the fast clock (the same loop, unpaced) it stays running
# for a few wall seconds, long enough to act on it, without wall-clock deadlines that
# a loaded shared test machine could miss (the realtime clock is benchmarked instead)
LONG = [{"exercise_id": "elbow-flexion", "repetitions": 10, "speed": 1.0}]
STATES = ("idle", "armed", "running", "paused", "completed", "stopped", "faulted", "aborted")


def _patient(client, actor, code="P-001", **kw) -> int:
    r = client.post("/api/v1/patients", json=patient_body(code, **kw), headers=actor.headers)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _session(client, actor, pid, clock="fast", **kw) -> int:
    body = {
        "patient_id": pid,
        "mode": "passive",
        "exercises": ELBOW,
        "controller": "rbf-ftsmc-pp",
        "clock": clock,
        **kw,
    }
    r = client.post("/api/v1/sessions", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    assert r.json()["state"] == "idle"
    return r.json()["id"]


def _wait(client, actor, sid, states, timeout=30.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = client.get(f"/api/v1/sessions/{sid}", headers=actor.headers).json()
        if s["state"] in states:
            return s
        time.sleep(0.05)
    raise AssertionError(f"session {sid} never reached {states}: {s}")


def _act(client, actor, sid, action, code=200):
    r = client.post(f"/api/v1/sessions/{sid}/{action}", headers=actor.headers)
    assert r.status_code == code, (action, r.status_code, r.text)
    return r.json()


def _telemetry(client, actor, sid) -> list[dict]:
    r = client.get(f"/api/v1/sessions/{sid}/telemetry?format=csv", headers=actor.headers)
    assert r.status_code == 200, r.text
    return list(csv.DictReader(io.StringIO(r.text)))


def test_full_passive_session_over_rest_and_websocket(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice))
    token = alice.headers["Authorization"].split()[1]
    with client.websocket_connect(f"/api/v1/sessions/{sid}/stream?token={token}") as ws:
        head = ws.receive_json()
        assert head["columns"][:4] == ["t", "state", "q1", "q2"]
        started = _act(client, alice, sid, "start")
        assert started["state"] in ("running", "completed") and started["live"]
        seen_frames, states = 0, set()
        for _ in range(3000):  # bounded: ~100 s of 30 Hz messages (a loaded machine)
            msg = ws.receive_json()
            states.add(msg["state"])
            seen_frames += len(msg["frames"])
            if msg["state"] == "completed" and seen_frames:
                break
        assert "completed" in states and seen_frames > 10
    done = _wait(client, alice, sid, ("completed",))
    assert done["progress"] == pytest.approx(1.0) and done["fault"] is None
    proc = client.app.state.runtime.get(sid)
    assert proc.ended.wait(10)  # the process has ended and its telemetry file is closed
    m = client.get(f"/api/v1/sessions/{sid}/metrics", headers=alice.headers).json()
    ctl = m["control"]
    assert len(ctl["iae"]) == 7 and max(ctl["max_abs_error"]) < 0.05
    assert ctl["band_violations"] is not None
    assert m["range_of_motion_deg"]["max"][3] > 95.0  # the elbow reached ~100°
    rows = _telemetry(client, alice, sid)
    t = np.array([float(r["t_s"]) for r in rows if r["state"] == "running"])
    assert np.allclose(np.diff(t), 0.01, atol=1e-9)  # 100 Hz
    assert {
        "q_J4_rad",
        "q_ref_J4_rad",
        "e_J4_rad",
        "phi_J4_rad",
        "tau_J4_Nm",
        "s_J4_au",
        "state",
    } <= set(rows[0])
    e4 = np.array([float(r["e_J4_rad"]) for r in rows if r["state"] == "running"])
    phi4 = np.array([float(r["phi_J4_rad"]) for r in rows if r["state"] == "running"])
    assert np.all(np.abs(e4) < phi4)  # inside the prescribed band all along
    pq = client.get(f"/api/v1/sessions/{sid}/telemetry?format=parquet", headers=alice.headers)
    import pyarrow.parquet as parquet

    table = parquet.read_table(io.BytesIO(pq.content))
    assert table.num_rows == len(rows) and "tau7" in table.column_names


def test_estop_cuts_torque_within_a_period_and_latches(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), exercises=LONG)
    _act(client, alice, sid, "start")
    time.sleep(0.5)  # running, holding the arm up
    stopped = _act(client, alice, sid, "estop")
    assert stopped["state"] == "stopped" and stopped["latched"]
    assert "emergency stop" in stopped["fault"]
    time.sleep(1.2)  # the supervisor flushes the file at least every 0.5 s
    rows = _telemetry(client, alice, sid)
    at = client.app.state.runtime.get(sid).status["estop_at"]
    before = [r for r in rows if float(r["t_s"]) < at - 0.02]
    after = [r for r in rows if float(r["t_s"]) > at + 1e-3]  # one period later
    assert before, (at, rows[0]["t_s"], rows[-1]["t_s"], len(rows))
    assert max(abs(float(r["tau_J2_Nm"])) for r in before) > 1.0
    assert after and all(float(r[f"tau_J{j}_Nm"]) == 0.0 for r in after for j in range(1, 8))
    assert all(r["state"] == "stopped" for r in after)
    _act(client, alice, sid, "start", 409)  # latched: start needs a re-arm first
    q_braked = [float(after[-1][f"q_J{j}_rad"]) for j in range(1, 8)]
    rearmed = _act(client, alice, sid, "rearm")
    assert rearmed["state"] == "armed" and not rearmed["latched"]
    time.sleep(0.3)
    rows = _telemetry(client, alice, sid)
    q_now = [float(rows[-1][f"q_J{j}_rad"]) for j in range(1, 8)]
    assert np.allclose(q_now, q_braked, atol=1e-9)  # re-arming moved nothing
    assert _act(client, alice, sid, "start")["state"] == "running"
    _act(client, alice, sid, "stop")
    assert _wait(client, alice, sid, ("stopped",))["fault"] is None


def test_every_illegal_transition_is_409_with_a_reason(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), exercises=LONG)

    def illegal_in(state: str) -> None:
        for action, allowed in ACTIONS.items():
            if state not in allowed:
                r = client.post(f"/api/v1/sessions/{sid}/{action}", headers=alice.headers)
                assert r.status_code == 409, (state, action, r.text)
                assert f"that is {state}" in r.json()["detail"]

    illegal_in("idle")
    _act(client, alice, sid, "start")
    illegal_in("running")
    assert _act(client, alice, sid, "pause")["state"] == "paused"
    illegal_in("paused")
    assert _act(client, alice, sid, "resume")["state"] == "running"
    stopped = _act(client, alice, sid, "stop")
    assert stopped["state"] == "stopped", stopped["fault"]
    illegal_in("stopped")
    assert _act(client, alice, sid, "rearm")["state"] == "armed"
    illegal_in("armed")
    r = client.post(f"/api/v1/sessions/{sid}/explode", headers=alice.headers)
    assert r.status_code == 404 and "actions:" in r.json()["detail"]
    assert set(ACTIONS["estop"]) == set(STATES)  # the STOP button is never refused


def test_an_action_on_a_session_whose_process_just_ended_is_refused_for_its_state(
    client, team
) -> None:
    """A session completed a moment ago: its control process has ended, and the database
    has not heard yet (the runtime's events reach the row a moment later, through
    app.server.runtime_sync: held here). Pausing, resuming or stopping it is refused for
    the state it is in (409), as the session's own answer shows it; pause and stop were a
    503 "the session has no live control process" (found by the stateful API run)."""
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), exercises=LONG)

    def row_state() -> str:
        with client.app.state.sessionmaker() as db:
            row = db.get(TherapySession, sid)
            assert row is not None
            return row.state

    _act(client, alice, sid, "start")
    deadline = time.monotonic() + 120.0  # bounds for a loaded machine
    while row_state() != "running":  # the database has heard of the start
        assert time.monotonic() < deadline
        time.sleep(0.02)
    with client.app.state.runtime_sync._lock:  # and hears nothing more meanwhile
        while (s := client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json())["live"]:
            assert time.monotonic() < deadline, s  # ten repetitions, fast clock: seconds
            time.sleep(0.05)
        assert s["state"] == "completed", s
        assert row_state() == "running"  # the case: the row is behind
        for action in ("pause", "resume", "stop"):
            r = client.post(f"/api/v1/sessions/{sid}/{action}", headers=alice.headers)
            assert r.status_code == 409, (action, r.status_code, r.text)
            assert "that is completed" in r.json()["detail"], r.text
    assert _wait(client, alice, sid, ("completed",))["fault"] is None


def test_an_action_the_web_side_sends_to_a_process_that_just_ended_is_refused_for_its_state(
    client, team, monkeypatch
) -> None:
    """The same moment seen from the runtime: the web side still holds the last status
    it heard ("running"; the runtime's "ended" comes a moment later: its view is held
    there), so it sends the pause on, and the control runtime, whose process has ended,
    refuses it for the state it ended in (409). It answered "the session has no live
    control process", a 503 (the stateful API run found it for a stop right after a
    short session completed)."""
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice))
    _act(client, alice, sid, "start")
    deadline = time.monotonic() + 60.0  # one repetition on the fast clock
    while (s := client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json())["live"]:
        assert time.monotonic() < deadline, s
        time.sleep(0.05)
    assert s["state"] == "completed", s
    heard = LiveSession(sid)
    heard.status = {"state": "running"}
    runtime = client.app.state.runtime
    monkeypatch.setattr(runtime, "live", lambda i: heard if i == sid else None)
    for action in ("pause", "stop"):
        r = client.post(f"/api/v1/sessions/{sid}/{action}", headers=alice.headers)
        assert r.status_code == 409, (action, r.status_code, r.text)
        assert "that is completed" in r.json()["detail"], r.text


def test_paused_session_holds_the_reference(client, team) -> None:
    """Paused, the reference brakes to rest within PAUSE_RAMP_S (no step: see
    tests/runtime/test_pause_smooth.py), then stands still."""
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), exercises=LONG)
    _act(client, alice, sid, "start")
    time.sleep(0.5)
    _act(client, alice, sid, "pause")
    time.sleep(1.0)
    _act(client, alice, sid, "stop")
    rows = [r for r in _telemetry(client, alice, sid) if r["state"] == "paused"]
    t0 = float(rows[0]["t_s"])
    rows = [r for r in rows if float(r["t_s"]) > t0 + PAUSE_RAMP_S + 0.01]
    assert len(rows) > 50
    q_ref = np.array([[float(r[f"q_ref_J{j}_rad"]) for j in range(1, 8)] for r in rows])
    assert np.abs(q_ref - q_ref[0]).max() < 1e-12  # the reference stands still


def test_access_rules(client, team) -> None:
    alice, bob = team.alice, team.bob
    sid = _session(client, alice, _patient(client, alice))
    assert client.get(f"/api/v1/sessions/{sid}").status_code == 401
    assert client.post(f"/api/v1/sessions/{sid}/start").status_code == 401
    for path in ("", "/metrics", "/telemetry"):
        assert client.get(f"/api/v1/sessions/{sid}{path}", headers=bob.headers).status_code == 404
    assert client.post(f"/api/v1/sessions/{sid}/estop", headers=bob.headers).status_code == 404
    listed = client.get("/api/v1/sessions", headers=bob.headers).json()
    assert listed["total"] == 0
    assert client.get(f"/api/v1/sessions/{sid}", headers=team.admin.headers).status_code == 200
    bob_token = bob.headers["Authorization"].split()[1]
    for url, code in (
        (f"/api/v1/sessions/{sid}/stream", 4401),
        (f"/api/v1/sessions/{sid}/stream?token=garbage", 4401),
        (f"/api/v1/sessions/{sid}/stream?token={bob_token}", 4404),
    ):
        with pytest.raises(WebSocketDisconnect) as exc, client.websocket_connect(url) as ws:
            ws.receive_json()
        assert exc.value.code == code


@pytest.mark.parametrize(
    ("change", "status", "words"),
    [
        ({"controller": "lqr"}, 422, "unknown controller"),
        ({"gains": {"k": -5}}, 422, "invalid gains"),
        ({"gains": {"gamma2": 1.5}}, 422, "gamma2"),
        ({"gains": {"no_such_gain": 1}}, 422, "unknown gain"),
        ({"exercises": []}, 422, ""),
        ({"exercises": [{"exercise_id": "juggling"}]}, 422, "unknown exercise"),
        ({"exercises": [{"exercise_id": "elbow-flexion", "speed": 40}]}, 422, ""),
        ({"exercises": [{"exercise_id": "elbow-flexion", "repetitions": 0}]}, 422, ""),
        ({"mode": "turbo"}, 422, ""),
        ({"plant": {"kind": "hardware"}}, 422, "host"),
        ({"plant": {"kind": "hardware", "host": "127.0.0.1", "port": 9}}, 422, "real time"),
        ({"patient_id": 999999}, 404, "patient"),
        ({"patient_id": 2**110}, 422, "less than or equal"),  # overflowed SQLite (a 500)
    ],
)
def test_bad_session_input_is_a_clear_4xx(client, team, change, status, words) -> None:
    alice = team.alice
    pid = _patient(client, alice)
    body = {
        "patient_id": pid,
        "mode": "passive",
        "exercises": ELBOW,
        "controller": "rbf-ftsmc-pp",
        "clock": "fast",
        **change,
    }
    r = client.post("/api/v1/sessions", json=body, headers=alice.headers)
    assert r.status_code == status, r.text
    assert words in str(r.json()["detail"])
    assert client.get("/api/v1/sessions", headers=alice.headers).json()["total"] == 0


def test_a_plan_outside_the_patients_range_of_motion_is_refused(client, team) -> None:
    alice = team.alice
    upper = [100.0, 120.0, 60.0, 60.0, 70.0, 15.0, 50.0]  # elbow ROM ends at 60°
    pid = _patient(client, alice, rom_upper_deg=upper)
    body = {"patient_id": pid, "exercises": ELBOW, "clock": "fast"}
    r = client.post("/api/v1/sessions", json=body, headers=alice.headers)
    assert r.status_code == 422
    assert "elbow-flexion: Elbow: the exercise reaches " in r.json()["detail"]
    assert "past the patient's limit of 60°" in r.json()["detail"]


def test_bad_ids(client, team) -> None:
    h = team.alice.headers
    assert client.get("/api/v1/sessions/424242", headers=h).status_code == 404
    assert client.get("/api/v1/sessions/abc", headers=h).status_code == 422
    assert client.post("/api/v1/sessions/0/start", headers=h).status_code == 422


def test_session_changes_are_audited(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), gains={"beta3": 2.0})
    _act(client, alice, sid, "estop")
    entries = client.get("/api/v1/audit?limit=200", headers=team.admin.headers).json()["items"]
    actions = [(e["action"], e["target"]) for e in entries]
    assert ("session.create", f"session:{sid}") in actions
    assert ("session.estop", f"session:{sid}") in actions
    created = next(e for e in entries if e["action"] == "session.create")
    assert created["detail"]["gains"] == {"beta3": 2.0}
    assert math.isfinite(created["detail"]["patient_id"])
