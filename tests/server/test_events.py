"""Session events: the journal's ingest (idempotent, unknown sessions skipped, listener
e-stops audited, the row's fault only forward), web-side events, and
``GET /api/v1/sessions/{id}/events`` (owner or admin, oldest first).

Runs on SQLite, and on PostgreSQL too when ``EXOREHAB_TEST_PG_URL`` is set (the
``database_url`` fixture). Sessions are rows made directly in the database: no control
process is needed to have a timeline (the app is made without a runtime).
"""

from __future__ import annotations

from collections import Counter
from datetime import UTC, datetime

import pytest
from fastapi import FastAPI
from sqlalchemy import func, select

from app.server import Settings, create_app, events
from app.server.models import AuditEntry, Patient, SessionEvent, TherapySession

from .conftest import Team

TS = 1765780000.125  # [unix s] exactly representable: ``at`` must come back exact
FAULT = "the elbow moved at 117°/s, over its 90°/s limit"


@pytest.fixture
def app(settings: Settings) -> FastAPI:
    return create_app(settings, runtime=None)


def _session(app: FastAPI, therapist_id: int, code: str = "P-1", **row) -> int:
    with app.state.sessionmaker() as db:
        patient = Patient(
            code=code,
            height_m=1.7,
            mass_kg=70.0,
            arm_side="right",
            rom_lower_deg=[-30.0] * 7,
            rom_upper_deg=[30.0] * 7,
            mas_level=1,
            therapist_id=therapist_id,
        )
        db.add(patient)
        db.flush()
        session = TherapySession(
            patient_id=patient.id,
            therapist_id=therapist_id,
            mode="passive",
            exercises=[{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}],
            controller="rbf-ftsmc-pp",
            plant={"kind": "sim"},
            clock="realtime",
            **row,
        )
        db.add(session)
        db.commit()
        return session.id


def entry(seq: int, session: int, event: str, state: str, frm: str | None, **kw) -> dict:
    e = {
        "v": 1,
        "seq": seq,
        "ts": TS + seq,
        "session": session,
        "event": event,
        "state": state,
        "from": frm,
        "reason": None,
        "who": None,
        "user_id": None,
        "via": None,
        "session_t": float(seq),
    }
    e.update(kw)
    return e


def fault_rearm_stop(sid: int, first: int = 1, who: str = "alice") -> list[dict]:
    """A session started, faulted, re-armed, started again and stopped."""
    return [
        entry(first, sid, "start", "running", "armed", who=who),
        entry(first + 1, sid, "fault", "faulted", "running", reason=FAULT),
        entry(first + 2, sid, "rearm", "armed", "faulted", who=who),
        entry(first + 3, sid, "start", "running", "armed", who=who),
        entry(first + 4, sid, "stop", "stopped", "running", who=who),
    ]


def _ingest(app: FastAPI, entries: list, skipped: Counter | None = None) -> int:
    with app.state.sessionmaker() as db:
        n = events.ingest(db, entries, skipped=skipped)
        db.commit()
        return n


def _count(app: FastAPI, model=SessionEvent, **where) -> int:
    with app.state.sessionmaker() as db:
        q = select(func.count()).select_from(model)
        for k, v in where.items():
            q = q.where(getattr(model, k) == v)
        return db.scalar(q) or 0


def _events(client, actor, sid: int) -> list[dict]:
    r = client.get(f"/api/v1/sessions/{sid}/events", headers=actor.headers)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["session_id"] == sid
    return body["events"]


# ---------------------------------------------------------------- ingest


def test_ingest_is_idempotent_on_seq(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    entries = fault_rearm_stop(sid)
    assert _ingest(app, entries) == 5
    assert _ingest(app, entries) == 0  # the same entries again: nothing added
    assert _ingest(app, [*entries[2:], entries[0]]) == 0  # any part, any order
    assert _count(app, session_id=sid) == 5
    more = [entry(6, sid, "rearm", "armed", "stopped")]
    assert _ingest(app, entries + more) == 1  # a replay from the start adds only the new
    assert _count(app, session_id=sid) == 6


def test_an_entry_twice_in_one_batch_is_stored_once(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    e = entry(1, sid, "start", "running", "armed")
    assert _ingest(app, [e, dict(e), e]) == 1
    assert _count(app, session_id=sid) == 1


def test_entries_of_unknown_sessions_are_skipped_and_counted(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    skipped: Counter = Counter()
    entries = [
        entry(1, sid, "start", "running", "armed"),
        entry(2, sid + 1000, "start", "running", "armed"),
        entry(3, 2**31 - 1, "fault", "faulted", "running", reason="x"),
        entry(4, sid, "pause", "paused", "running"),
    ]
    assert _ingest(app, entries, skipped) == 2
    assert skipped == Counter({"unknown session": 2})
    assert _count(app) == 2
    # skipped, not marked as seen: once the session exists... it still does not, so again
    assert _ingest(app, entries, skipped) == 0
    assert skipped == Counter({"unknown session": 4})


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"v": 2}, "unsupported version"),
        ({"seq": None}, "bad seq"),
        ({"seq": "5"}, "bad seq"),
        ({"seq": True}, "bad seq"),
        ({"seq": -1}, "bad seq"),
        ({"session": 2**40}, "bad session"),  # beyond any id: never a query on PostgreSQL
        ({"event": "explode"}, "bad event"),
        ({"state": "flying"}, "bad state"),
        ({"from": "nowhere"}, "bad from"),
        ({"ts": float("nan")}, "bad ts"),
        ({"ts": 1e300}, "bad ts"),
        ({"session_t": "soon"}, "bad session_t"),
        ({"user_id": 0}, "bad user_id"),
        ({"reason": 5}, "bad reason"),
    ],
)
def test_malformed_entries_are_skipped_never_raised(app, client, team, change, why) -> None:
    sid = _session(app, team.alice.id)
    skipped: Counter = Counter()
    good = entry(1, sid, "start", "running", "armed")
    bad = {**entry(2, sid, "fault", "faulted", "running"), **change}
    assert _ingest(app, [bad, good, "not an entry", None], skipped) == 1
    assert skipped == Counter({why: 1, "not an object": 2})


def test_ingest_stores_every_field(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    e = entry(17, sid, "fault", "faulted", "running", reason=FAULT, session_t=12.345)
    e["ts"] = TS
    assert _ingest(app, [e]) == 1
    with app.state.sessionmaker() as db:
        row = db.scalars(select(SessionEvent)).one()
        assert (row.session_id, row.seq, row.kind, row.state, row.from_state) == (
            sid,
            17,
            "fault",
            "faulted",
            "running",
        )
        assert row.at == datetime.fromtimestamp(TS, UTC)  # aware UTC, to the microsecond
        assert (row.reason, row.who, row.session_t) == (FAULT, None, 12.345)


def test_a_missing_state_is_the_one_the_event_enters(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    assert _ingest(app, [entry(1, sid, "estop", None, "running")]) == 1  # type: ignore[arg-type]
    assert _events(client, team.alice, sid)[0]["state"] == "stopped"


def test_who_falls_back_to_the_user_ids_name(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    _ingest(
        app,
        [
            entry(1, sid, "start", "running", "armed", user_id=team.alice.id),
            entry(2, sid, "stop", "stopped", "running", user_id=team.bob.id, who="bob-tablet"),
        ],
    )
    assert [e["who"] for e in _events(client, team.alice, sid)] == ["alice", "bob-tablet"]


# ---------------------------------------------------------------- audit of listener e-stops


def test_estops_through_the_listener_are_audited_with_who(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    entries = [
        entry(1, sid, "start", "running", "armed", user_id=team.alice.id),
        # bob, at the next robot, stops alice's session on the runtime's own listener
        entry(
            2,
            sid,
            "estop",
            "stopped",
            "running",
            who="bob",
            user_id=team.bob.id,
            via="estop-listener",
        ),
        # a STOP through the dashboard (already audited by its route): not again
        entry(3, sid, "estop", "stopped", "stopped", who="alice", user_id=team.alice.id),
        # a session's view token: no user
        entry(4, sid, "estop", "stopped", "stopped", via="estop-listener"),
    ]
    assert _ingest(app, entries) == 4
    assert _ingest(app, entries) == 0
    with app.state.sessionmaker() as db:
        rows = db.scalars(
            select(AuditEntry).where(AuditEntry.action == "session.estop").order_by(AuditEntry.id)
        ).all()
        assert [(r.user_id, r.target, r.detail) for r in rows] == [
            (team.bob.id, f"session:{sid}", {"via": "estop-listener", "seq": 2}),
            (None, f"session:{sid}", {"via": "estop-listener", "seq": 4}),
        ]


def test_an_unknown_user_id_is_audited_without_a_user(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    e = entry(1, sid, "estop", "stopped", "running", user_id=999_999, via="estop-listener")
    assert _ingest(app, [e]) == 1  # no foreign-key failure
    with app.state.sessionmaker() as db:
        audit = db.scalars(select(AuditEntry).where(AuditEntry.action == "session.estop")).one()
        assert audit.user_id is None and audit.detail == {"via": "estop-listener", "seq": 1}


# ---------------------------------------------------------------- the fault is history


def test_a_fault_then_rearm_and_stop_keeps_the_fault(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    _ingest(app, fault_rearm_stop(sid))
    got = _events(client, team.alice, sid)
    assert [(e["kind"], e["state"], e["from_state"]) for e in got] == [
        ("start", "running", "armed"),
        ("fault", "faulted", "running"),
        ("rearm", "armed", "faulted"),
        ("start", "running", "armed"),
        ("stop", "stopped", "running"),
    ]
    assert got[1]["reason"] == FAULT and got[1]["session_t"] == 2.0
    assert [e["seq"] for e in got] == [1, 2, 3, 4, 5]
    # the row's fault moved forward to the fault and the re-arm did not erase it (the
    # API shows it as the session's last fault; its "fault" is what holds it now)
    with app.state.sessionmaker() as db:
        assert db.get(TherapySession, sid).fault == FAULT
    r = client.get(f"/api/v1/sessions/{sid}", headers=team.alice.headers)
    assert r.json()["last_fault"] == FAULT


def test_the_rows_fault_moves_forward_only(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    _ingest(app, [entry(5, sid, "estop", "stopped", "running", reason="emergency stop pressed")])
    _ingest(app, [entry(3, sid, "fault", "faulted", "running", reason="an older fault")])
    with app.state.sessionmaker() as db:
        assert db.get(TherapySession, sid).fault == "emergency stop pressed"
    _ingest(
        app,
        [
            entry(6, sid, "rearm", "armed", "stopped"),
            entry(7, sid, "fault", "faulted", "running", reason="new"),
        ],
    )
    with app.state.sessionmaker() as db:
        assert db.get(TherapySession, sid).fault == "new"
    _ingest(app, [entry(8, sid, "rearm", "armed", "faulted")])
    with app.state.sessionmaker() as db:
        assert db.get(TherapySession, sid).fault == "new"


# ---------------------------------------------------------------- web-side events


def test_record_a_web_side_abort(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id, state="running")
    why = "the server stopped while the session was running; nothing moves until it is re-armed"
    with app.state.sessionmaker() as db:
        ev = events.record(db, sid, "abort", from_state="running", reason=why)
        db.commit()
        assert (ev.seq, ev.state) == (None, "aborted")
        assert db.get(TherapySession, sid).fault == why
    (got,) = _events(client, team.alice, sid)
    assert (got["kind"], got["state"], got["from_state"], got["reason"]) == (
        "abort",
        "aborted",
        "running",
        why,
    )
    assert got["seq"] is None and got["session_t"] is None
    # web-side events have no seq: any number of them is fine
    with app.state.sessionmaker() as db:
        events.record(db, sid, "rearm", from_state="aborted", who="alice")
        db.commit()
    assert [e["kind"] for e in _events(client, team.alice, sid)] == ["abort", "rearm"]


def test_record_refuses_unknown_kinds_and_states(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    with app.state.sessionmaker() as db:
        with pytest.raises(ValueError, match="kind"):
            events.record(db, sid, "explode")
        with pytest.raises(ValueError, match="state"):
            events.record(db, sid, "stop", state="flying")


# ---------------------------------------------------------------- the endpoint


def test_events_come_oldest_first(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    other = _session(app, team.alice.id, code="P-2")
    entries = fault_rearm_stop(sid) + fault_rearm_stop(other, first=100)
    _ingest(app, list(reversed(entries)))  # stored newest first
    with app.state.sessionmaker() as db:  # an abort the web side recorded, between two
        events.record(
            db, sid, "abort", at=datetime.fromtimestamp(TS + 2.5, UTC), reason="server restarted"
        )
        db.commit()
    got = _events(client, team.alice, sid)
    assert [e["seq"] for e in got] == [1, 2, None, 3, 4, 5]
    assert [e["at"] for e in got] == sorted(e["at"] for e in got)
    assert [e["seq"] for e in _events(client, team.alice, other)] == [100, 101, 102, 103, 104]


def test_a_session_without_events_has_an_empty_timeline(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    assert _events(client, team.alice, sid) == []


def test_events_follow_the_sessions_access_rule(app, client, team: Team) -> None:
    sid = _session(app, team.alice.id)
    _ingest(app, fault_rearm_stop(sid))
    url = f"/api/v1/sessions/{sid}/events"
    assert len(_events(client, team.alice, sid)) == 5  # the owner
    assert len(_events(client, team.admin, sid)) == 5  # an admin
    r = client.get(url, headers=team.bob.headers)  # another therapist: not even its existence
    assert r.status_code == 404, r.text
    assert client.get(f"/api/v1/sessions/{sid}", headers=team.bob.headers).status_code == 404
    assert client.get(url).status_code == 401
    assert client.get(url, headers={"Authorization": "Bearer nonsense"}).status_code == 401
    assert (
        client.get(f"/api/v1/sessions/{sid + 1}/events", headers=team.admin.headers).status_code
        == 404
    )
    for bad in ("0", "-1", "x", str(2**40)):
        r = client.get(f"/api/v1/sessions/{bad}/events", headers=team.admin.headers)
        assert r.status_code == 422, (bad, r.status_code)


def test_the_events_route_is_in_the_openapi_schema(client) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    assert "get" in paths["/api/v1/sessions/{session_id}/events"]
