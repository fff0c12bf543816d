"""Through the public API: a session's completion, progress and repetitions are what the
measured arm did (``app.runtime.worker``), and the live status, ``GET /sessions/{id}``,
``GET /sessions/{id}/metrics``, the stored record and the timeline all say the same.

Real runtime, real control processes, the fast clock; ``plant.patient_capability``
makes the simulated patient try to do the plan. Waits are bounded.
"""

from __future__ import annotations

import time

from app.server.models import TherapySession

from .test_runtime_api import _events
from .test_sessions import _act, _patient, _session, _wait


def _record(client, sid: int, timeout: float = 30.0) -> TherapySession:
    """The stored row once the runtime's end of the session has reached it: the control
    process's last status (``loop_health.process_ended``, stored by
    ``app.server.runtime_sync`` after the runtime client has seen ``ended``)."""
    deadline = time.monotonic() + timeout
    while True:
        with client.app.state.sessionmaker() as db:
            row = db.get(TherapySession, sid)
            assert row is not None
            done = row.state == "completed" and (row.metrics or {}).get("repetitions")
            if done and (row.loop_health or {}).get("process_ended"):
                db.expunge(row)
                return row
        assert time.monotonic() < deadline, "the session's end never reached the database"
        time.sleep(0.1)


def _ended(client, actor, sid: int) -> tuple[dict, dict, TherapySession]:
    _act(client, actor, sid, "start")
    s = _wait(client, actor, sid, ("completed", "stopped", "faulted"), timeout=240)
    assert s["state"] == "completed", s
    row = _record(client, sid)
    s = client.get(f"/api/v1/sessions/{sid}", headers=actor.headers).json()
    m = client.get(f"/api/v1/sessions/{sid}/metrics", headers=actor.headers).json()
    return s, m, row


def test_an_active_patient_who_does_not_move_is_not_completed_100(client, team) -> None:
    """The issue's measurement: the simulated patient never moved, yet the session said
    "completed, 100 %, 1 repetition". Now: completed when the time allowance ran out,
    with 0 repetitions, the progress covered, and why, everywhere."""
    alice = team.alice
    ex = [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}]
    sid = _session(client, alice, _patient(client, alice), mode="active", exercises=ex)
    s, m, row = _ended(client, alice, sid)
    assert s["repetitions_done"] == 0 and s["repetitions_planned"] == 1
    assert s["progress"] < 0.02
    assert "the time for the plan ran out" in s["end_reason"]
    assert "0 of 1 repetitions done" in s["end_reason"]
    assert m["repetitions_done"] == 0 and m["progress"] == s["progress"]
    assert m["end_reason"] == s["end_reason"] == row.metrics["end_reason"]
    assert row.repetitions_done == 0 and row.progress == s["progress"]
    complete = [e for e in _events(client, alice, sid, "complete") if e["kind"] == "complete"]
    assert complete and complete[0]["reason"] == s["end_reason"]  # the timeline says it too


def test_an_assistive_patient_who_moves_does_the_planned_repetitions(client, team) -> None:
    """No assistance at all: the patient's effort alone takes the arm through the plan;
    the repetitions counted equal the plan's, in the status, the metrics and the row."""
    alice = team.alice
    ex = [{"exercise_id": "elbow-flexion", "repetitions": 2, "speed": 1.0}]
    sid = _session(
        client,
        alice,
        _patient(client, alice),
        mode="assistive",
        assistance=0.0,
        exercises=ex,
        plant={"kind": "sim", "patient_capability": 1.0},
    )
    s, m, row = _ended(client, alice, sid)
    assert s["repetitions_done"] == 2 == s["repetitions_planned"]
    assert s["progress"] == 1.0 and s["end_reason"] is None
    assert m["repetitions_done"] == 2 and m["control"]["repetitions"]["done"] == [2]
    assert row.repetitions_done == 2 and row.progress == 1.0
    # and it was the patient's work (control.participation): in the record and the API
    assert s["participation"] > 0.8
    assert m["participation"] == s["participation"] == row.metrics["participation"]


def test_the_simulated_patients_capability_is_checked(client, team) -> None:
    alice = team.alice
    pid = _patient(client, alice)
    body = {"patient_id": pid, "exercises": [{"exercise_id": "elbow-flexion"}], "clock": "fast"}
    for plant in (
        {"kind": "sim", "patient_capability": 1.5},
        {"kind": "sim", "patient_capability": -0.1},
    ):
        r = client.post("/api/v1/sessions", json={**body, "plant": plant}, headers=alice.headers)
        assert r.status_code == 422, r.text
    hw = {"kind": "hardware", "host": "127.0.0.1", "port": 4000, "patient_capability": 1.0}
    r = client.post(
        "/api/v1/sessions",
        json={**body, "clock": "realtime", "plant": hw},
        headers=alice.headers,
    )
    assert r.status_code == 422 and "simulated patient" in r.json()["detail"], r.text


def test_a_rest_between_repetitions_is_bounded_and_kept(client, team) -> None:
    alice = team.alice
    pid = _patient(client, alice)
    ex = {"exercise_id": "elbow-flexion", "repetitions": 2}
    for bad in (60.5, -1.0, "5"):
        body = {"patient_id": pid, "exercises": [{**ex, "rest_s": bad}], "clock": "fast"}
        r = client.post("/api/v1/sessions", json=body, headers=alice.headers)
        assert r.status_code == 422 and "rest_s" in r.text, (bad, r.text)
    sid = _session(client, alice, pid, exercises=[{**ex, "rest_s": 60}])
    s = client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json()
    assert s["exercises"][0]["rest_s"] == 60.0
    plain = _session(client, alice, pid, exercises=[ex])  # no rest by default
    s = client.get(f"/api/v1/sessions/{plain}", headers=alice.headers).json()
    assert s["exercises"][0]["rest_s"] == 0.0
