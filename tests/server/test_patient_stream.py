"""The live stream as the patient screen reads it (``static/js/pages/patient_screen.js``):
with the session's viewing token (``POST …/view-token``), no login. It opens that
session's stream and nothing else; its first message carries the plan's repetitions,
every later one the exercise and the repetition in progress; a revoked token closes it
(4401, ``security.guard_socket``).

In a browser: ``tests/e2e/test_patient_screen.py``."""

from __future__ import annotations

import pytest
from starlette.websockets import WebSocketDisconnect

from app.server import security

from .conftest import patient_body, refused_code

PLAN = [
    {"exercise_id": "elbow-flexion", "repetitions": 3, "speed": 1.0},
    {"exercise_id": "elbow-flexion", "repetitions": 2, "speed": 1.0},
]


def _session(client, actor, code: str, plan: list | None = None, clock: str = "realtime") -> int:
    """A new idle passive session of a new patient ``code`` of ``actor``'s."""
    r = client.post("/api/v1/patients", json=patient_body(code), headers=actor.headers)
    assert r.status_code == 201, r.text
    plan = plan or PLAN[:1]
    body = {"patient_id": r.json()["id"], "mode": "passive", "exercises": plan, "clock": clock}
    r = client.post("/api/v1/sessions", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _view_token(client, actor, what: str) -> str:
    r = client.post(f"/api/v1/{what}/view-token", headers=actor.headers)
    assert r.status_code == 200, r.text
    return str(r.json()["token"])


def _stream(sid: int, token: str) -> str:
    return f"/api/v1/sessions/{sid}/stream?token={token}"


def test_a_view_token_opens_its_own_sessions_stream_with_the_plan(client, team) -> None:
    sid = _session(client, team.alice, "P-PLAN", PLAN)
    view = _view_token(client, team.alice, f"sessions/{sid}")
    with client.websocket_connect(_stream(sid, view)) as ws:
        first = ws.receive_json()
        assert first["columns"][:4] == ["t", "state", "q1", "q2"]
        assert first["repetitions"] == [3, 2]
        head = ws.receive_json()
        assert {"state", "exercise_index", "repetition", "frames"} <= set(head)
        assert head["state"] is None and head["repetition"] is None  # not started


def test_a_view_token_opens_no_other_stream(client, team) -> None:
    sid = _session(client, team.alice, "P-MINE")
    other = _session(client, team.alice, "P-OTHER")
    view = _view_token(client, team.alice, f"sessions/{sid}")
    assert refused_code(client, _stream(other, view)) == 4401
    exercise = _view_token(client, team.alice, "exercises/elbow-flexion")
    assert refused_code(client, _stream(sid, exercise)) == 4401
    # another therapist's session stays hidden, whatever the token
    bobs = _session(client, team.bob, "P-BOB")
    assert refused_code(client, _stream(bobs, view)) == 4401


def test_a_revoked_view_token_closes_the_open_stream(client, team, monkeypatch) -> None:
    monkeypatch.setattr(security, "SOCKET_RECHECK_S", 0.1)
    sid = _session(client, team.alice, "P-REVOKED")
    view = _view_token(client, team.alice, f"sessions/{sid}")
    with client.websocket_connect(_stream(sid, view)) as ws:
        ws.receive_json()
        r = client.post("/api/v1/auth/logout", headers=team.alice.headers)
        assert r.status_code == 204
        with pytest.raises(WebSocketDisconnect) as closed:
            for _ in range(3000):  # bounded: ~100 s of 30 Hz messages
                ws.receive_json()
        assert closed.value.code == 4401


def test_the_stream_says_which_repetition_is_in_progress(client, team) -> None:
    plan = [{"exercise_id": "elbow-flexion", "repetitions": 3, "speed": 1.0}]
    sid = _session(client, team.alice, "P-FAST", plan, clock="fast")
    view = _view_token(client, team.alice, f"sessions/{sid}")
    with client.websocket_connect(_stream(sid, view)) as ws:
        ws.receive_json()
        r = client.post(f"/api/v1/sessions/{sid}/start", headers=team.alice.headers)
        assert r.status_code == 200, r.text
        seen: set[int] = set()
        for _ in range(6000):  # bounded: ~200 s of 30 Hz messages (a loaded machine)
            msg = ws.receive_json()
            if msg["state"] == "running" and isinstance(msg["repetition"], int):
                assert msg["exercise_index"] == 0
                seen.add(msg["repetition"])
            if msg["state"] == "completed":
                break
        assert msg["state"] == "completed"
        assert seen and seen <= {0, 1, 2} and max(seen) >= 1, seen
