"""The runtime's events into the database: nothing is lost when the database fails.

A fake runtime client (the real one is tested through the API) and the real database.
"""

from __future__ import annotations

from typing import Any

import pytest
from sqlalchemy import select
from sqlalchemy.exc import OperationalError

from app.server import events, migrate
from app.server import runtime_sync as rs
from app.server.db import make_engine, make_sessionmaker
from app.server.models import Patient, SessionEvent, TherapySession, User


class FakeRuntime:
    def __init__(self) -> None:
        self.journal: list[dict[str, Any]] = []
        self.listeners: list[Any] = []

    def subscribe(self, fn: Any) -> None:
        self.listeners.append(fn)

    def journal_since(self, after: int) -> list[dict[str, Any]]:
        return [e for e in self.journal if e["seq"] > after]

    def emit(self, msg: dict[str, Any]) -> None:
        for fn in self.listeners:
            fn(msg)

    def append(self, event: str, state: str, old: str, reason: str | None = None) -> dict:
        entry = {
            "v": 1,
            "seq": len(self.journal) + 1,
            "ts": 1765780000.0 + len(self.journal),
            "session": 1,
            "event": event,
            "state": state,
            "from": old,
            "reason": reason,
            "who": None,
            "user_id": None,
            "via": None,
            "session_t": 1.0 + len(self.journal),
        }
        self.journal.append(entry)
        return entry


@pytest.fixture
def db(database_url: str):
    migrate.upgrade(database_url)
    engine = make_engine(database_url)
    maker = make_sessionmaker(engine)
    with maker() as s:
        u = User(username="alice", password_hash="x", role="therapist")
        s.add(u)
        s.flush()
        p = Patient(
            code="P-1",
            height_m=1.7,
            mass_kg=70,
            arm_side="right",
            mas_level=0,
            rom_lower_deg=[-30.0] * 7,
            rom_upper_deg=[30.0] * 7,
            therapist_id=u.id,
        )
        s.add(p)
        s.flush()
        s.add(
            TherapySession(
                patient_id=p.id,
                therapist_id=u.id,
                mode="passive",
                exercises=[],
                controller="pd-gravity",
                gains={},
                plant={"kind": "sim"},
                clock="fast",
                state="armed",
            )
        )
        s.commit()
    yield maker
    engine.dispose()


def _kinds(maker) -> list[str]:
    with maker() as s:
        return list(s.scalars(select(SessionEvent.kind).order_by(SessionEvent.seq)))


def test_journal_entries_become_the_timeline_and_the_rows_state(db) -> None:
    rt = FakeRuntime()
    rs.RuntimeSync(rt, db)  # type: ignore[arg-type]
    rt.emit({"ev": "journal", "entry": rt.append("start", "running", "armed")})
    rt.emit({"ev": "journal", "entry": rt.append("fault", "faulted", "running", "J4 too fast")})
    assert _kinds(db) == ["start", "fault"]
    with db() as s:
        row = s.get(TherapySession, 1)
        assert row is not None
        assert row.state == "faulted" and row.fault == "J4 too fast" and row.ended_at is not None


def test_a_database_failure_loses_no_journal_entry(db, monkeypatch) -> None:
    rt = FakeRuntime()
    sync = rs.RuntimeSync(rt, db)  # type: ignore[arg-type]
    real = events.ingest
    calls = {"n": 0}

    def failing(*a: Any, **kw: Any) -> int:
        calls["n"] += 1
        if calls["n"] == 1:
            raise OperationalError("INSERT", {}, Exception("the pool is empty"))
        return real(*a, **kw)

    monkeypatch.setattr(events, "ingest", failing)
    rt.emit({"ev": "journal", "entry": rt.append("start", "running", "armed")})
    assert _kinds(db) == []  # not stored yet …
    rt.append("pause", "paused", "running")  # … and one more the web side never saw
    rt.emit({"ev": "tick"})  # too soon: the retry waits RETRY_S
    assert _kinds(db) == []
    sync._tried -= rs.RETRY_S  # RETRY_S later (no wall clock in the test)
    rt.emit({"ev": "tick"})
    assert _kinds(db) == ["start", "pause"]
    with db() as s:
        row = s.get(TherapySession, 1)
        assert row is not None and row.state == "paused"
    rt.emit({"ev": "journal", "entry": rt.journal[-1]})  # a late duplicate adds nothing
    assert _kinds(db) == ["start", "pause"]
