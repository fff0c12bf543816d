"""A re-arm or a range-of-motion edit that meets a control process ending.

A stopped session's control process stays braked for ``braked_linger_s`` and then
exits. A re-arm the web side sends while it still sees that process live can reach the
runtime after the exit; so can a live range-of-motion edit. The runtime then answers
``ended`` (``app.runtime.protocol.CODES``): the re-arm becomes a new launch from where
the arm was, and the edit has nothing to narrow. Before, both answered 503 (the re-arm's
seen in a loaded CI run)."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.runtime.manager import LiveSession, RuntimeManager, SessionEnded
from app.server.models import TherapySession
from app.server.routers import sessions as sessions_router

from .conftest import Team, patient_body

PATIENTS = "/api/v1/patients"
SESSIONS = "/api/v1/sessions"
ELBOW = [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}]
Q_SEEN = [0.0, 0.1, 0.0, 0.7, 0.0, 0.0, 0.0]  # where the arm was braked [rad]


def _seen(sid: int, state: str) -> LiveSession:
    """What the web side last heard of the session: a braked process, alive."""
    seen = LiveSession(sid)
    seen.status = {"state": state, "q": Q_SEEN, "pid": 4321}
    return seen


class EndingRuntime(RuntimeManager):
    """A runtime whose braked process exits while the request travels: ``command``
    and ``limits`` answer ``ended``, as ``app.runtime.supervisor`` does then (no
    supervisor behind it: every method the routers call is its own)."""

    def __init__(self, app: FastAPI) -> None:  # no socket, no supervisor: not super()
        self.settings = app.state.settings
        self.rt_cpu = None
        self.seen: dict[int, LiveSession] = {}
        self.commands: list[tuple[int, str]] = []
        self.launched: list[tuple[Any, str, str | None]] = []

    def live(self, sid: int) -> Any:
        return self.seen.get(sid)

    def get(self, sid: int) -> Any:
        return self.seen.get(sid)

    def estop_url(self, sid: int) -> str:
        return f"http://127.0.0.1:1/estop/{sid}"

    def command(self, sid: int, action: str, *_a: Any, **_kw: Any) -> dict[str, Any]:
        self.commands.append((sid, action))
        raise SessionEnded("the session has no live control process")

    def launch(
        self, spec: Any, action: str = "start", from_state: str | None = None, **_kw: Any
    ) -> dict[str, Any]:
        self.launched.append((spec, action, from_state))
        return {"state": "armed", "latched": False}

    def limits(self, sid: int, *_a: Any, **_kw: Any) -> dict[str, Any]:
        raise SessionEnded("the session has no live control process")


def _new_session(client: TestClient, app: FastAPI, team: Team, rt: RuntimeManager) -> int:
    """A new session of alice's, its actions relayed to ``rt``."""
    app.dependency_overrides[sessions_router._runtime] = lambda: rt
    r = client.post(PATIENTS, json=patient_body(), headers=team.alice.headers)
    assert r.status_code == 201, r.text
    body = {"patient_id": r.json()["id"], "exercises": ELBOW, "clock": "fast"}
    r = client.post(SESSIONS, json=body, headers=team.alice.headers)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


@pytest.fixture
def stopped(client: TestClient, app: FastAPI, team: Team) -> tuple[EndingRuntime, int]:
    """A stopped session whose braked process the web side still sees, and the runtime
    in which it is ending."""
    rt = EndingRuntime(app)
    sid = _new_session(client, app, team, rt)
    with app.state.sessionmaker() as db:
        row = db.get(TherapySession, sid)
        assert row is not None
        row.state = "stopped"
        db.commit()
    rt.seen[sid] = _seen(sid, "stopped")
    return rt, sid


def test_a_rearm_that_meets_the_process_ending_launches_a_new_one(
    client: TestClient, team: Team, stopped: tuple[EndingRuntime, int]
) -> None:
    rt, sid = stopped

    r = client.post(f"{SESSIONS}/{sid}/rearm", headers=team.alice.headers)
    assert r.status_code == 200, r.text
    assert rt.commands == [(sid, "rearm")]  # the live process was asked first
    assert len(rt.launched) == 1
    spec, action, from_state = rt.launched[0]
    assert (action, from_state) == ("rearm", "stopped")
    assert spec.session_id == sid and spec.q0 == tuple(Q_SEEN)  # from where the arm was
    assert [p.exercise_id for p in spec.plan] == ["elbow-flexion"]


def test_other_actions_that_meet_the_process_ending_are_not_relaunched(
    client: TestClient, team: Team, stopped: tuple[EndingRuntime, int]
) -> None:
    rt, sid = stopped
    rt.seen[sid].status["state"] = "running"  # the web side still saw it run

    r = client.post(f"{SESSIONS}/{sid}/stop", headers=team.alice.headers)
    assert r.status_code == 503, r.text
    assert rt.launched == []  # a stop never starts a process


def test_a_range_edit_that_meets_the_process_ending_is_saved(
    client: TestClient, app: FastAPI, team: Team, stopped: tuple[EndingRuntime, int]
) -> None:
    rt, sid = stopped
    app.state.runtime = rt
    with app.state.sessionmaker() as db:
        row = db.get(TherapySession, sid)
        assert row is not None
        pid = row.patient_id
    upper = patient_body()["rom_upper_deg"]
    upper[3] -= 10.0

    try:
        r = client.patch(
            f"{PATIENTS}/{pid}", json={"rom_upper_deg": upper}, headers=team.alice.headers
        )
    finally:
        app.state.runtime = None  # the app's own (none): the lifespan stops that one
    assert r.status_code == 200, r.text
    assert r.json()["rom_upper_deg"][3] == upper[3]


class LaggingRuntime(EndingRuntime):
    """A runtime whose answer to an action comes before its status event: the web
    side's live status still says where the session was (a loaded CI run: a start
    answered 'armed', the status event 'running' arriving a moment later)."""

    def command(self, sid: int, action: str, *_a: Any, **_kw: Any) -> dict[str, Any]:
        self.commands.append((sid, action))
        return {
            "state": {"pause": "paused", "estop": "stopped"}[action],
            "latched": action == "estop",
            "fault": "emergency stop (alice)" if action == "estop" else None,
        }

    def launch(
        self, spec: Any, action: str = "start", from_state: str | None = None, **_kw: Any
    ) -> dict[str, Any]:
        self.launched.append((spec, action, from_state))
        self.seen[spec.session_id] = _seen(spec.session_id, "armed")  # its last status
        return {"state": "running", "latched": False}


@pytest.mark.parametrize(
    ("before", "action", "after"),
    [("idle", "start", "running"), ("running", "pause", "paused"), ("running", "estop", "stopped")],
)
def test_an_action_answers_the_state_the_runtime_answered(
    client: TestClient, app: FastAPI, team: Team, before: str, action: str, after: str
) -> None:
    rt = LaggingRuntime(app)
    sid = _new_session(client, app, team, rt)
    if before != "idle":
        rt.seen[sid] = _seen(sid, before)  # live, and the status not yet changed

    r = client.post(f"{SESSIONS}/{sid}/{action}", headers=team.alice.headers)
    assert r.status_code == 200, r.text
    assert r.json()["state"] == after
    # the latch and the fault come with the answered state (an e-stop's reply said
    # "stopped", not latched, in a loaded CI run on ecef319)
    assert r.json()["latched"] == (action == "estop")
    assert r.json()["fault"] == ("emergency stop (alice)" if action == "estop" else None)
    assert rt.get(sid).state == ("armed" if before == "idle" else before)  # still lagging


def test_a_later_state_than_the_answer_is_kept(
    client: TestClient, app: FastAPI, team: Team
) -> None:
    """A short session may have completed between the runtime's answer and the reply:
    the newer state stands."""
    rt = LaggingRuntime(app)
    sid = _new_session(client, app, team, rt)
    rt.seen[sid] = _seen(sid, "running")
    answer = rt.command

    def then_completed(s: int, action: str, *a: Any, **kw: Any) -> dict[str, Any]:
        got = answer(s, action, *a, **kw)
        rt.seen[s].status["state"] = "completed"  # its status event came first
        return got

    rt.command = then_completed  # type: ignore[method-assign]
    r = client.post(f"{SESSIONS}/{sid}/pause", headers=team.alice.headers)
    assert r.status_code == 200, r.text
    assert r.json()["state"] == "completed"
