"""A course of therapy through the API: the clinic's time zone, patients' diagnosis,
affected side, search, sort and last session, a session's clinical record (notes,
pain VAS, fatigue Borg CR10, sign-off; ``PATCH /sessions/{id}``), the progress
endpoint, and migration 0005 up and down.

Sessions that ended are made in two ways: one real fast-clock session run to its end
(the runtime's own metrics: range of motion, tracking error), and, where the subject
is the record or the arithmetic of the progress report rather than the run, sessions
whose start, end and metrics are written into the database as the runtime's sync
writes them (``_ran``), on chosen dates.
"""

from __future__ import annotations

import math
import time
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from app.server import Settings, create_app, migrate
from app.server.cli import main
from app.server.db import make_engine
from app.server.exercises import builtin_specs
from app.server.models import TherapySession

from .conftest import Actor, Team, patient_body, token_headers

API = "/api/v1"
ELBOW = [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}]


def _patient(client: TestClient, actor: Actor, code: str = "P-001", **kw: Any) -> dict:
    r = client.post(f"{API}/patients", json=patient_body(code, **kw), headers=actor.headers)
    assert r.status_code == 201, r.text
    return r.json()


def _session(client: TestClient, actor: Actor, pid: int, **kw: Any) -> int:
    body = {"patient_id": pid, "mode": "passive", "exercises": ELBOW, "clock": "fast", **kw}
    r = client.post(f"{API}/sessions", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _ran(
    client: TestClient,
    sid: int,
    started: datetime,
    state: str = "completed",
    metrics: dict | None = None,
    minutes: float = 20.0,
) -> None:
    """Session ``sid`` as the runtime's sync leaves it once it ended: its start, end,
    state and metrics (``app.server.runtime_sync``)."""
    with client.app.state.sessionmaker() as db:
        row = db.get(TherapySession, sid)
        assert row is not None
        row.state = state
        row.started_at = started
        row.ended_at = started + timedelta(minutes=minutes)
        row.metrics = metrics
        db.commit()


def _patch(client: TestClient, actor: Actor, sid: int, body: dict, code: int = 200) -> dict:
    r = client.patch(f"{API}/sessions/{sid}", json=body, headers=actor.headers)
    assert r.status_code == code, r.text
    return r.json()


def _audit(client: TestClient, team: Team, target: str) -> list[dict]:
    items = client.get(f"{API}/audit?limit=500", headers=team.admin.headers).json()["items"]
    return [e for e in items if e["target"] == target]


# -- the clinic's time zone ------------------------------------------------------------


def test_the_clinic_time_zone_defaults_to_utc_and_refuses_unknown_names(tmp_path) -> None:
    assert Settings(data_dir=tmp_path).clinic_tz == "UTC"
    assert Settings(data_dir=tmp_path, clinic_tz="Europe/Paris").clinic_zone.key == "Europe/Paris"
    for bad in ("Europe/Atlantis", "", "../../etc/passwd", "/etc/localtime", "GMT+25"):
        with pytest.raises(ValidationError, match="is not a time zone: give an IANA name"):
            Settings(data_dir=tmp_path, clinic_tz=bad)


def test_serve_refuses_to_start_with_an_unknown_time_zone(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("EXOREHAB_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("EXOREHAB_CLINIC_TZ", "Europe/Atlantis")
    assert main(["serve", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "EXOREHAB_CLINIC_TZ='Europe/Atlantis' is not a time zone" in err, err


def test_the_dashboard_learns_the_clinic_time_zone(tmp_path, database_url) -> None:
    settings = Settings(
        data_dir=tmp_path / "d",
        database_url=database_url,
        clinic_tz="Asia/Tokyo",
        clinic_language="fr",
    )
    with TestClient(create_app(settings, runtime=None)) as client:
        assert client.get(f"{API}/clinic").status_code == 401  # signed in only
        from .conftest import add_user

        uid = add_user(client.app, "carol", "therapist")
        r = client.get(f"{API}/clinic", headers=token_headers(client.app, uid))
        assert r.status_code == 200 and r.json() == {
            "time_zone": "Asia/Tokyo",
            "language": "fr",  # the default of accounts that have not chosen
            "languages": ["en", "fr"],
        }


# -- patients: new fields, search, sort, last session ----------------------------------


def test_diagnosis_and_affected_side_are_kept_and_checked(client, team) -> None:
    alice = team.alice
    p = _patient(client, alice, diagnosis="Left hemiparesis after stroke", affected_side="left")
    assert (p["diagnosis"], p["affected_side"], p["last_session_at"]) == (
        "Left hemiparesis after stroke",
        "left",
        None,
    )
    plain = _patient(client, alice, "P-002")
    assert (plain["diagnosis"], plain["affected_side"]) == ("", None)  # not recorded
    for body, where in (
        ({"affected_side": "middle"}, "affected_side"),
        ({"affected_side": "LEFT"}, "affected_side"),
        ({"diagnosis": "x" * 201}, "diagnosis"),
        ({"diagnosis": "bad\x00text"}, "diagnosis"),
    ):
        r = client.patch(f"{API}/patients/{p['id']}", json=body, headers=alice.headers)
        assert r.status_code == 422, (body, r.text)
        assert r.json()["detail"][0]["loc"][-1] == where, r.text
    r = client.patch(
        f"{API}/patients/{p['id']}",
        json={"affected_side": "both", "diagnosis": "Bilateral"},
        headers=alice.headers,
    )
    assert r.status_code == 200 and r.json()["affected_side"] == "both", r.text
    r = client.patch(
        f"{API}/patients/{p['id']}", json={"affected_side": None}, headers=alice.headers
    )
    assert r.status_code == 200 and r.json()["affected_side"] is None  # back to "not recorded"
    assert client.get(f"{API}/patients/{p['id']}", headers=alice.headers).json()["diagnosis"] == (
        "Bilateral"
    )
    updates = [
        e for e in _audit(client, team, f"patient:{p['id']}") if e["action"] == "patient.update"
    ]
    assert {"fields": ["diagnosis", "affected_side"]} in [e["detail"] for e in updates]
    assert all("Bilateral" not in str(e["detail"]) for e in updates)  # names, not contents


def _codes(client: TestClient, actor: Actor, **params: str) -> list[str]:
    r = client.get(f"{API}/patients", params=params, headers=actor.headers)
    assert r.status_code == 200, r.text
    page = r.json()
    assert page["total"] == len(page["items"]) or page["total"] > page["limit"]
    return [p["code"] for p in page["items"]]


def test_patients_are_searched_by_code_or_diagnosis_in_any_case(client, team) -> None:
    alice, bob = team.alice, team.bob
    _patient(client, alice, "PB-001", diagnosis="Stroke, left hemiparesis")
    _patient(client, alice, "PB-002", diagnosis="Spinal cord injury C6")
    _patient(client, alice, "XS-100", diagnosis="stroke (100% recovered?)")
    _patient(client, alice, "X_S-9", diagnosis="")
    _patient(client, bob, "PB-003", diagnosis="Stroke")  # not alice's
    assert sorted(_codes(client, alice, q="stroke")) == ["PB-001", "XS-100"]
    assert sorted(_codes(client, alice, q="STROKE")) == ["PB-001", "XS-100"]
    assert sorted(_codes(client, alice, q="pb-")) == ["PB-001", "PB-002"]
    assert _codes(client, alice, q="c6") == ["PB-002"]
    assert _codes(client, alice, q="100%") == ["XS-100"]  # % is a character, not a wildcard
    assert _codes(client, alice, q="X_S") == ["X_S-9"]  # so is _
    assert _codes(client, alice, q="%") == ["XS-100"]
    assert _codes(client, alice, q="nothing like it") == []
    assert _codes(client, bob, q="stroke") == ["PB-003"]
    assert sorted(_codes(client, team.admin, q="stroke")) == ["PB-001", "PB-003", "XS-100"]
    r = client.get(f"{API}/patients", params={"q": "x" * 101}, headers=alice.headers)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "q"], r.text


def test_patients_sort_by_code_creation_and_last_session(client, team) -> None:
    alice = team.alice
    ids = {c: _patient(client, alice, c)["id"] for c in ("b-2", "A-1", "c-3", "D-4")}
    day = datetime(2026, 3, 2, 9, 0, tzinfo=UTC)
    # c-3 was seen last, A-1 before it (twice: its latest counts), b-2 earlier; D-4 never
    starts = {
        "A-1": [day, day + timedelta(days=5)],
        "b-2": [day + timedelta(days=1)],
        "c-3": [day + timedelta(days=9)],
    }
    for code, times in starts.items():
        for at in times:
            _ran(client, _session(client, alice, ids[code]), at)
    _session(client, alice, ids["D-4"])  # planned, never started: not a last session
    assert _codes(client, alice) == ["b-2", "A-1", "c-3", "D-4"]  # created, the default
    assert _codes(client, alice, sort="-created") == ["D-4", "c-3", "A-1", "b-2"]
    assert _codes(client, alice, sort="code") == ["A-1", "b-2", "c-3", "D-4"]  # any case
    assert _codes(client, alice, sort="-code") == ["D-4", "c-3", "b-2", "A-1"]
    assert _codes(client, alice, sort="-last_session") == ["c-3", "A-1", "b-2", "D-4"]
    assert _codes(client, alice, sort="last_session") == ["b-2", "A-1", "c-3", "D-4"]
    assert _codes(client, alice, sort="-last_session", limit="2", offset="1") == ["A-1", "b-2"]
    page = client.get(f"{API}/patients", headers=alice.headers).json()["items"]
    last = {p["code"]: p["last_session_at"] for p in page}
    assert datetime.fromisoformat(last["A-1"]) == day + timedelta(days=5)  # aware UTC
    assert last["D-4"] is None
    one = client.get(f"{API}/patients/{ids['c-3']}", headers=alice.headers).json()
    assert datetime.fromisoformat(one["last_session_at"]) == day + timedelta(days=9)
    for bad in ("name", "last", "+code", "code,created"):
        r = client.get(f"{API}/patients", params={"sort": bad}, headers=alice.headers)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "sort"], bad


# -- a session's clinical record -------------------------------------------------------


def test_notes_and_pain_before_go_in_before_the_start_the_rest_after_the_end(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice)["id"])
    s = _patch(client, alice, sid, {"notes": "Tired today; shoulder sore.", "pain_before": 3.5})
    assert (s["notes"], s["pain_before"], s["state"]) == (
        "Tired today; shoulder sore.",
        3.5,
        "idle",
    )
    for body, words in (
        ({"pain_after": 2}, "pain after the session can be recorded once the session has ended"),
        ({"fatigue": 4}, "fatigue can be recorded once the session has ended; session"),
        ({"signed_off": True}, "the sign-off can be recorded once the session has ended"),
    ):
        r = client.patch(f"{API}/sessions/{sid}", json=body, headers=alice.headers)
        assert r.status_code == 409 and words in r.json()["detail"], r.text
        assert "is idle" in r.json()["detail"]
    s = client.get(f"{API}/sessions/{sid}", headers=alice.headers).json()
    assert (s["pain_after"], s["fatigue"], s["signed_off_at"]) == (None, None, None)
    _ran(client, sid, datetime.now(UTC) - timedelta(hours=1), state="stopped")
    s = _patch(client, alice, sid, {"pain_after": 1.5, "fatigue": 0.5})
    assert (s["pain_before"], s["pain_after"], s["fatigue"]) == (3.5, 1.5, 0.5)
    s = _patch(client, alice, sid, {"fatigue": None})  # cleared until the sign-off
    assert s["fatigue"] is None


@pytest.mark.parametrize(
    ("body", "loc", "words"),
    [
        ({"pain_before": 10.5}, "pain_before", "less than or equal to 10"),
        ({"pain_after": -1}, "pain_after", "greater than or equal to 0"),
        ({"fatigue": 0.3}, "fatigue", "not on Borg's CR10 scale"),
        ({"fatigue": 11}, "fatigue", "less than or equal to 10"),
        ({"fatigue": "3"}, "fatigue", "valid number"),
        ({"pain_before": True}, "pain_before", "valid number"),
        ({"signed_off": False}, "signed_off", "True"),
        ({"signed_off_by": "mallory"}, "signed_off_by", "Extra inputs"),
        ({"signed_off_at": "2026-01-01T00:00:00Z"}, "signed_off_at", "Extra inputs"),
        ({"notes": None}, None, "notes cannot be null"),
        ({"notes": "x" * 4001}, "notes", "at most 4000"),
    ],
)
def test_bad_scores_are_a_422_naming_the_field(client, team, body, loc, words) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice)["id"])
    _ran(client, sid, datetime.now(UTC) - timedelta(hours=1))
    r = client.patch(f"{API}/sessions/{sid}", json=body, headers=alice.headers)
    assert r.status_code == 422, r.text
    err = r.json()["detail"][0]
    assert words in err["msg"], err
    if loc is not None:
        assert err["loc"][-1] == loc, err
    s = client.get(f"{API}/sessions/{sid}", headers=alice.headers).json()
    assert (s["notes"], s["pain_before"], s["pain_after"], s["fatigue"]) == ("", None, None, None)


def test_fatigue_takes_every_half_step_of_cr10(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice)["id"])
    _ran(client, sid, datetime.now(UTC) - timedelta(hours=1))
    for k in range(21):
        assert _patch(client, alice, sid, {"fatigue": k / 2})["fatigue"] == k / 2


def test_the_sign_off_is_the_signed_in_user_now_and_freezes_the_record(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice)["id"])
    _patch(client, alice, sid, {"pain_before": 4})
    _ran(client, sid, datetime.now(UTC) - timedelta(hours=1))
    before = datetime.now(UTC)
    s = _patch(client, alice, sid, {"pain_after": 2, "fatigue": 3.5, "signed_off": True})
    after = datetime.now(UTC)
    assert (s["signed_off_by"], s["signed_off_by_id"]) == ("alice", alice.id)
    assert before - timedelta(seconds=1) <= datetime.fromisoformat(s["signed_off_at"]) <= after
    assert (s["pain_before"], s["pain_after"], s["fatigue"]) == (4, 2, 3.5)
    frozen = ({"pain_after": 5}, {"fatigue": 1}, {"pain_before": 0}, {"notes": "later"})
    for body in (*frozen, {"signed_off": True}):
        r = client.patch(f"{API}/sessions/{sid}", json=body, headers=alice.headers)
        assert r.status_code == 409, (body, r.text)
        assert "was signed off by alice" in r.json()["detail"]
        assert "its record is final" in r.json()["detail"]
    s = client.get(f"{API}/sessions/{sid}", headers=alice.headers).json()
    assert (s["pain_after"], s["fatigue"], s["notes"], s["signed_off_by"]) == (2, 3.5, "", "alice")
    # an admin signs off as themself, whoever owns the session
    sid2 = _session(client, alice, s["patient_id"])
    _ran(client, sid2, datetime.now(UTC) - timedelta(hours=2))
    s2 = _patch(client, team.admin, sid2, {"signed_off": True})
    assert (s2["signed_off_by"], s2["signed_off_by_id"]) == ("admin", team.admin.id)


def test_a_signed_off_session_is_not_re_armed_or_started_again(client, team) -> None:
    """The sign-off makes the record final: a stopped, signed-off session answers 409 to
    a re-arm and a start (naming who signed it off); nothing starts."""
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice)["id"])
    _ran(client, sid, datetime.now(UTC) - timedelta(hours=1), state="stopped")
    _patch(client, alice, sid, {"signed_off": True})
    for action in ("rearm", "start"):
        r = client.post(f"{API}/sessions/{sid}/{action}", headers=alice.headers)
        assert r.status_code == 409, (action, r.text)
        if action == "rearm":  # a start of a stopped session is refused by its state too
            assert "was signed off by alice" in r.json()["detail"]
            assert "plan a new session" in r.json()["detail"]
    assert client.app.state.runtime.live(sid) is None
    assert client.get(f"{API}/sessions/{sid}", headers=alice.headers).json()["state"] == "stopped"


def test_another_therapists_session_is_not_found(client, team) -> None:
    sid = _session(client, team.alice, _patient(client, team.alice)["id"])
    r = client.patch(f"{API}/sessions/{sid}", json={"notes": "x"}, headers=team.bob.headers)
    assert r.status_code == 404, r.text
    assert client.get(f"{API}/sessions/{sid}", headers=team.alice.headers).json()["notes"] == ""


def test_every_change_of_the_record_is_audited_without_the_notes_text(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice)["id"])
    _patch(client, alice, sid, {"notes": "Secret words", "pain_before": 6})
    _patch(client, alice, sid, {"pain_before": 6})  # no change: nothing to audit
    _ran(client, sid, datetime.now(UTC) - timedelta(hours=1))
    _patch(client, alice, sid, {"pain_before": 5, "pain_after": 2})
    _patch(client, alice, sid, {"signed_off": True})
    entries = sorted(_audit(client, team, f"session:{sid}"), key=lambda e: e["id"])
    ours = [
        (e["action"], e["detail"], e["user_id"]) for e in entries if e["action"] != "session.create"
    ]
    assert ours == [
        (
            "session.record",
            {
                "fields": ["notes", "pain_before"],
                "scores": {"pain_before": {"from": None, "to": 6}},
            },
            alice.id,
        ),
        (
            "session.record",
            {
                "fields": ["pain_before", "pain_after"],
                "scores": {
                    "pain_before": {"from": 6, "to": 5},
                    "pain_after": {"from": None, "to": 2},
                },
            },
            alice.id,
        ),
        (
            "session.sign_off",
            {"scores": {"pain_before": 5, "pain_after": 2, "fatigue": None}},
            alice.id,
        ),
    ]
    assert "Secret" not in str(entries)


# -- progress --------------------------------------------------------------------------


def _metrics(
    rom_lo: list[float], rom_hi: list[float], ise: list[float], emax: list[float], duration: float
) -> dict:
    """Session metrics as the runtime stores them (``control.metrics``, radians; the
    range reached in degrees: ``app.runtime.worker``)."""
    return {
        "samples": 1000,
        "duration": duration,
        "iae": [0.0] * 7,
        "ise": ise,
        "max_abs_error": emax,
        "rom_min_deg": rom_lo,
        "rom_max_deg": rom_hi,
    }


@pytest.fixture
def paris(tmp_path, database_url) -> TestClient:
    settings = Settings(
        data_dir=tmp_path / "paris",
        database_url=database_url,
        clinic_tz="Europe/Paris",
        web_timeout_s=10.0,
        heartbeat_timeout_s=5.0,
    )
    with TestClient(create_app(settings)) as client:
        yield client


def test_progress_lists_each_started_session_on_the_clinics_day(paris, database_url) -> None:
    from .conftest import add_user

    client = paris
    uid = add_user(client.app, "dora", "therapist")
    dora = Actor(uid, "dora", token_headers(client.app, uid))
    other = add_user(client.app, "eve", "therapist")
    eve = Actor(other, "eve", token_headers(client.app, other))
    pid = _patient(client, dora, "C-1")["id"]
    # 23:30 UTC on 1 March is 00:30 on 2 March in Paris (UTC+1 in winter)
    t1 = datetime(2026, 3, 1, 23, 30, tzinfo=UTC)
    t2 = datetime(2026, 3, 9, 8, 0, tzinfo=UTC)
    t3 = datetime(2026, 3, 30, 21, 59, tzinfo=UTC)  # summer time (UTC+2): 23:59 on the 30th
    lo = [0.0, 0.0, 0.0, 12.5, 0.0, 0.0, 0.0]
    hi = [0.5, 0.0, 0.0, 88.0, 0.0, 0.0, 0.0]
    ise = [1e-6, 0.0, 0.0, 4e-4, 0.0, 0.0, 0.0]
    emax = [0.001, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0]
    s1 = _session(client, dora, pid, mode="assistive", assistance=0.7)
    _ran(client, s1, t1, metrics=_metrics(lo, hi, ise, emax, 100.0))
    s2 = _session(client, dora, pid)
    _ran(client, s2, t2, state="stopped", metrics=None)  # stopped before any metrics
    s3 = _session(client, dora, pid)
    _ran(client, s3, t3, metrics=_metrics(lo, [v + 5 for v in hi], ise, emax, 50.0))
    _session(client, dora, pid)  # planned, never started: not in the course
    scores = {"pain_before": 6, "pain_after": 4, "fatigue": 2.5}
    _patch(client, dora, s1, {**scores, "notes": "Went well.", "signed_off": True})

    r = client.get(f"{API}/patients/{pid}/progress", headers=dora.headers)
    assert r.status_code == 200, r.text
    got = r.json()
    assert (got["patient_id"], got["code"], got["time_zone"]) == (pid, "C-1", "Europe/Paris")
    assert [s["session_id"] for s in got["sessions"]] == [s1, s2, s3]
    assert [s["date"] for s in got["sessions"]] == ["2026-03-02", "2026-03-09", "2026-03-30"]
    first = got["sessions"][0]
    assert datetime.fromisoformat(first["started_at"]) == t1
    assert (first["mode"], first["assistance"], first["state"]) == ("assistive", 0.7, "completed")
    name = builtin_specs()["elbow-flexion"].name
    assert first["exercises"] == [
        {"exercise_id": "elbow-flexion", "name": name, "repetitions": 1, "speed": 1.0}
    ]
    assert first["duration_s"] == 20 * 60
    assert first["rom_min_deg"] == lo and first["rom_max_deg"] == hi
    assert first["rom_range_deg"][3] == pytest.approx(75.5)
    rms = [math.degrees(math.sqrt(v / 100.0)) for v in ise]
    assert first["tracking_error_rms_deg"] == pytest.approx(rms, abs=1e-4)
    assert first["tracking_error_rms_deg"][3] == pytest.approx(0.1146, abs=1e-4)  # 2 mrad
    emax_deg = [math.degrees(v) for v in emax]
    assert first["tracking_error_max_deg"] == pytest.approx(emax_deg, abs=1e-4)
    assert (first["pain_before"], first["pain_after"], first["fatigue"]) == (6, 4, 2.5)
    assert (first["notes"], got["sessions"][1]["notes"]) == ("Went well.", "")
    assert first["signed_off_by"] == "dora" and first["signed_off_at"]
    second = got["sessions"][1]
    assert second["rom_max_deg"] is None and second["tracking_error_rms_deg"] is None
    assert got["sessions"][2]["tracking_error_rms_deg"] == pytest.approx(
        [math.degrees(math.sqrt(v / 50.0)) for v in ise], abs=1e-4
    )

    def days(**params: str) -> list[str]:
        r = client.get(f"{API}/patients/{pid}/progress", params=params, headers=dora.headers)
        assert r.status_code == 200, r.text
        return [s["date"] for s in r.json()["sessions"]]

    # the clinic's days, both ends included
    assert days(**{"from": "2026-03-02"}) == ["2026-03-02", "2026-03-09", "2026-03-30"]
    assert days(**{"from": "2026-03-03"}) == ["2026-03-09", "2026-03-30"]
    assert days(to="2026-03-01") == []  # 23:30 UTC on the 1st is the 2nd in Paris
    assert days(to="2026-03-02") == ["2026-03-02"]
    assert days(**{"from": "2026-03-09", "to": "2026-03-29"}) == ["2026-03-09"]
    assert days(**{"from": "2026-03-30", "to": "2026-03-30"}) == ["2026-03-30"]
    for params, loc in (
        ({"from": "2026-03-10", "to": "2026-03-09"}, "to"),
        ({"from": "yesterday"}, "from"),
        ({"to": "2026-02-30"}, "to"),
        ({"from": "0001-01-01"}, "from"),
        ({"to": "9999-12-31"}, "to"),
    ):
        r = client.get(f"{API}/patients/{pid}/progress", params=params, headers=dora.headers)
        assert r.status_code == 422, (params, r.text)
        assert r.json()["detail"][0]["loc"][-1] == loc, r.text
    assert client.get(f"{API}/patients/{pid}/progress", headers=eve.headers).status_code == 404


def test_a_real_session_reaches_the_record_the_progress_and_the_last_session(client, team) -> None:
    """A fast-clock session run to its end by the control runtime: its record takes the
    scores, and the progress shows the range the elbow reached and its tracking error."""
    alice = team.alice
    pid = _patient(client, alice)["id"]
    sid = _session(client, alice, pid)
    _patch(client, alice, sid, {"pain_before": 5})
    r = client.post(f"{API}/sessions/{sid}/start", headers=alice.headers)
    assert r.status_code == 200, r.text
    deadline = time.monotonic() + 120  # bounded: a loaded machine
    s = r.json()
    while s["state"] != "completed" and time.monotonic() < deadline:
        assert s["state"] in ("armed", "running"), s
        r = client.patch(f"{API}/sessions/{sid}", json={"pain_after": 1}, headers=alice.headers)
        if s["state"] == "running" and r.status_code != 200:  # not ended yet: refused
            assert r.status_code == 409 and "is running" in r.json()["detail"], r.text
        time.sleep(0.1)
        s = client.get(f"{API}/sessions/{sid}", headers=alice.headers).json()
    assert s["state"] == "completed", s
    assert client.app.state.runtime.get(sid).ended.wait(30)
    deadline = time.monotonic() + 30  # the runtime's last metrics reach the row
    while time.monotonic() < deadline:
        prog = client.get(f"{API}/patients/{pid}/progress", headers=alice.headers).json()
        item = prog["sessions"][0] if prog["sessions"] else {}
        if item.get("rom_max_deg") and item.get("state") == "completed":
            break
        time.sleep(0.2)
    s = _patch(client, alice, sid, {"pain_after": 2, "fatigue": 1.5, "signed_off": True})
    assert (s["pain_before"], s["pain_after"], s["fatigue"]) == (5, 2, 1.5)
    prog = client.get(f"{API}/patients/{pid}/progress", headers=alice.headers).json()
    (item,) = prog["sessions"]
    assert item["rom_max_deg"][3] > 95.0 and item["rom_min_deg"][3] < 15.0  # elbow 10→100°
    assert item["rom_range_deg"][3] > 80.0
    assert 0.0 < item["tracking_error_rms_deg"][3] <= item["tracking_error_max_deg"][3] < 3.0
    assert (item["pain_before"], item["pain_after"], item["fatigue"]) == (5, 2, 1.5)
    assert item["repetitions_done"] == 1 and item["date"] == s["started_at"][:10]  # UTC
    patient = client.get(f"{API}/patients/{pid}", headers=alice.headers).json()
    assert datetime.fromisoformat(patient["last_session_at"]) == datetime.fromisoformat(
        s["started_at"]
    )


# -- migration 0005 --------------------------------------------------------------------


def _columns(url: str, table: str) -> set[str]:
    engine = make_engine(url)
    try:
        return {c["name"] for c in inspect(engine).get_columns(table)}
    finally:
        engine.dispose()


NEW_PATIENT = {"diagnosis", "affected_side"}
NEW_SESSION = {
    "notes",
    "pain_before",
    "pain_after",
    "fatigue",
    "signed_off_by_id",
    "signed_off_by",
    "signed_off_at",
}


def test_migration_0005_adds_the_columns_keeps_the_rows_and_goes_back(database_url) -> None:
    migrate.upgrade(database_url, "0004")
    assert not NEW_PATIENT & _columns(database_url, "patients")
    assert not NEW_SESSION & _columns(database_url, "sessions")
    engine = make_engine(database_url)
    t = "2026-01-02 03:04:05"
    with engine.begin() as conn:
        conn.execute(text(
            "INSERT INTO users (id, username, username_key, password_hash, role, created_at) "
            "VALUES (1, 'u', 'u', 'h', 'therapist', :t)"), {"t": t})  # fmt: skip
        conn.execute(text(
            "INSERT INTO patients (id, code, height_m, mass_kg, arm_side, rom_lower_deg, "
            "rom_upper_deg, mas_level, notes, therapist_id, created_at, updated_at) VALUES "
            "(7, 'P-7', 1.8, 80, 'left', '[]', '[]', 2, 'n', 1, :t, :t)"), {"t": t})  # fmt: skip
        conn.execute(text(
            "INSERT INTO sessions (id, patient_id, therapist_id, mode, exercises, controller, "
            "gains, plant, clock, state, created_at) VALUES (3, 7, 1, 'passive', '[]', 'c', "
            "'{}', '{}', 'fast', 'completed', :t)"), {"t": t})  # fmt: skip
    engine.dispose()
    migrate.upgrade(database_url)
    assert _columns(database_url, "patients") >= NEW_PATIENT
    assert _columns(database_url, "sessions") >= NEW_SESSION
    engine = make_engine(database_url)
    with engine.begin() as conn:
        row = conn.execute(text("SELECT code, diagnosis, affected_side, notes FROM patients")).one()
        assert tuple(row) == ("P-7", "", None, "n")
        row = conn.execute(
            text("SELECT state, notes, pain_before, fatigue, signed_off_at FROM sessions")
        ).one()
        assert tuple(row) == ("completed", "", None, None, None)
        conn.execute(text("UPDATE sessions SET pain_before = 10, fatigue = 0.5, notes = 'ok'"))
        conn.execute(text("UPDATE patients SET affected_side = 'both', diagnosis = 'd'"))
    # the database itself refuses values off the scales
    for statement in (
        "UPDATE sessions SET pain_after = 10.5",
        "UPDATE sessions SET fatigue = -1",
        "UPDATE patients SET affected_side = 'up'",
    ):
        with engine.begin() as conn, pytest.raises(IntegrityError):
            conn.execute(text(statement))
    engine.dispose()
    migrate.downgrade(database_url, "0004")
    assert not NEW_PATIENT & _columns(database_url, "patients")
    assert not NEW_SESSION & _columns(database_url, "sessions")
    engine = make_engine(database_url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT id, code, notes FROM patients")).one() == (7, "P-7", "n")
        assert conn.execute(text("SELECT id, state FROM sessions")).one() == (3, "completed")
        assert migrate.current(conn) == "0004"
    engine.dispose()
    migrate.upgrade(database_url)  # and up again
    assert _columns(database_url, "sessions") >= NEW_SESSION
