"""Live limits through the public API: a patient's range of motion narrowed while their
session runs applies to that session's safety layer at once (the arm is stopped at the
new limit, or held where it is if it is already outside); a widened one waits for the
next session; both are audited with what applied.

A real runtime and control process per test, on the fast (non-real-time) clock. Waits
are bounded; no assertion is about wall-clock time. Every choice of a limit is made from
where the paused arm is (read from the telemetry), so each test takes one path whatever
the machine's speed.
"""

from __future__ import annotations

import math
import time

import pytest

from app.server import Settings

from .conftest import patient_body, tolerant_settings
from .test_runtime_api import _events
from .test_sessions import LONG, _act, _patient, _session, _telemetry, _wait

J4 = 3  # the elbow (0-based); elbow-flexion moves it 10° ↔ 100°
MARGIN_DEG = 3.0  # app.safety.SafetyConfig.position_margin
STOP_DEG = 3.0  # how far the protective stop's hold lets the arm go on or sag (test_safety)


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    return tolerant_settings(tmp_path, database_url)


def _rows_after(client, actor, sid, t: float, want: int = 5, timeout: float = 60.0) -> list:
    """Telemetry rows later than session time ``t`` once there are ``want`` of them."""
    deadline = time.monotonic() + timeout
    while True:
        rows = [r for r in _telemetry(client, actor, sid) if float(r["t_s"]) > t]
        if len(rows) >= want or time.monotonic() > deadline:
            return rows
        time.sleep(0.1)


def _q4_deg(row: dict) -> float:
    return math.degrees(float(row["q_J4_rad"]))  # the telemetry is in SI units (rad)


def _paused(client, actor, sid) -> tuple[float, float]:
    """Start the long session, pause it; ``(session time, J4 [°])`` where it is held."""
    _act(client, actor, sid, "start")
    _wait(client, actor, sid, ("running",))
    _act(client, actor, sid, "pause")
    _wait(client, actor, sid, ("paused",))  # the answer may precede it on a loaded machine
    deadline = time.monotonic() + 60.0
    while True:  # the file is flushed every 0.5 s: until it shows the held arm
        rows = [r for r in _telemetry(client, actor, sid) if r["state"] == "paused"]
        if len(rows) >= 5 or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert rows, "no telemetry of the paused session"
    return float(rows[-1]["t_s"]), _q4_deg(rows[-1])


def _paused_session(client, actor) -> tuple[int, int, float, float, list, list]:
    """A patient with a long session started and paused: ``(patient, session, session
    time and J4 [°] where it is held, the record's lower and upper limits)``."""
    pid = _patient(client, actor)
    sid = _session(client, actor, pid, exercises=LONG)
    t, x = _paused(client, actor, sid)
    body = patient_body()
    return pid, sid, t, x, list(body["rom_lower_deg"]), list(body["rom_upper_deg"])


def _get(client, actor, sid) -> dict:
    return client.get(f"/api/v1/sessions/{sid}", headers=actor.headers).json()


def _edit_rom(client, actor, pid, lower: list[float], upper: list[float]) -> None:
    r = client.patch(
        f"/api/v1/patients/{pid}",
        json={"rom_lower_deg": lower, "rom_upper_deg": upper},
        headers=actor.headers,
    )
    assert r.status_code == 200, r.text


def _last_limits_audit(client, admin) -> dict:
    r = client.get("/api/v1/audit?action=patient.limits", headers=admin.headers)
    assert r.status_code == 200, r.text
    items = r.json()["items"]
    assert items, "no patient.limits entry"
    return max(items, key=lambda e: e["id"])["detail"]


def test_a_narrowed_range_stops_the_arm_at_the_new_limit(client, team) -> None:
    alice = team.alice
    pid, sid, t_edit, x, lower, upper = _paused_session(client, alice)
    if x <= 90.0:  # the plan goes up to 100° in every repetition: narrow from above
        upper[J4] = round(x + 5.0)
        bound, side = upper[J4], +1
    else:  # near the top: narrow from below (the plan comes down to 10°)
        lower[J4] = round(x - 5.0)
        bound, side = lower[J4], -1
    _edit_rom(client, alice, pid, lower, upper)
    live = _last_limits_audit(client, team.admin)["live"]
    assert len(live) == 1, (live, _get(client, alice, sid))
    assert live[0]["session"] == sid and live[0]["state"] == "paused"
    assert live[0]["lower_deg"][J4] == pytest.approx(lower[J4])
    assert live[0]["upper_deg"][J4] == pytest.approx(upper[J4])
    assert live[0]["waits_for_next_session"] == []
    # still paused: the arm is inside the narrowed range (5° from it)
    assert _wait(client, alice, sid, ("paused",))["state"] == "paused"
    _act(client, alice, sid, "resume")
    s = _wait(client, alice, sid, ("faulted",), timeout=120.0)
    assert s["fault"].startswith("Elbow: ") and "outside its range of motion" in s["fault"]
    assert f"{bound:.0f}°" in s["fault"], s["fault"]
    events = _events(client, alice, sid, "fault")  # ingested a moment after the state
    faults = [e for e in events if e["kind"] == "fault"]
    assert len(faults) == 1 and "Elbow" in faults[0]["reason"], events
    # the arm stopped at the new limit (plus the margin and the hold), far from the
    # old one: before, it went on to 99.7°
    rows = _rows_after(client, alice, sid, t_edit, want=50)
    q4 = [_q4_deg(r) for r in rows if r["q_J4_rad"] not in ("", "nan")]
    beyond = max(side * (q - bound) for q in q4)
    assert beyond <= MARGIN_DEG + STOP_DEG, (bound, side, beyond)


def test_a_range_narrowed_below_the_arm_holds_it_where_it_is(client, team) -> None:
    alice = team.alice
    pid, sid, t_edit, x, lower, upper = _paused_session(client, alice)
    if x >= 20.0:  # the elbow is outside the narrowed range at once
        upper[J4] = round(x - 10.0)
    else:
        lower[J4] = round(x + 10.0)
    _edit_rom(client, alice, pid, lower, upper)
    s = _wait(client, alice, sid, ("faulted",), timeout=60.0)
    assert s["fault"].startswith("Elbow: ") and "outside its range of motion" in s["fault"]
    # the same reason in the reader's language: the joint in words, a decimal comma
    fr = client.get(
        f"/api/v1/sessions/{sid}", headers={**alice.headers, "Accept-Language": "fr"}
    ).json()
    assert fr["fault"].startswith("Coude : ") and "hors de son amplitude" in fr["fault"], fr
    assert "." not in fr["fault"], fr["fault"]  # "23,9°", not "23.9°"
    # held where it was (never driven into the new range), then braked
    rows = _rows_after(client, alice, sid, t_edit, want=50)
    q4 = [_q4_deg(r) for r in rows if r["q_J4_rad"] not in ("", "nan")]
    assert q4 and max(abs(q - x) for q in q4) < STOP_DEG, (x, min(q4), max(q4))


def test_a_widened_range_waits_for_the_next_session(client, team) -> None:
    alice = team.alice
    body = patient_body()
    pid, sid, _, _, lower, upper = _paused_session(client, alice)
    upper[J4] += 5.0  # wider: not for this session
    lower[1] -= 5.0  # wider: not for this session
    upper[0] -= 10.0  # J1 (not moved by the exercise) narrower: at once
    _edit_rom(client, alice, pid, lower, upper)
    (live,) = _last_limits_audit(client, team.admin)["live"]
    assert live["session"] == sid
    assert live["upper_deg"][J4] == pytest.approx(body["rom_upper_deg"][J4])  # as it was
    assert live["lower_deg"][1] == pytest.approx(body["rom_lower_deg"][1])
    assert live["upper_deg"][0] == pytest.approx(upper[0])
    assert live["waits_for_next_session"] == [2, 4]
    # the session goes on as it was
    _act(client, alice, sid, "resume")
    s = _wait(client, alice, sid, ("running", "completed", "faulted"))
    assert s["state"] in ("running", "completed") and s["fault"] is None, s
    stored = client.get(f"/api/v1/patients/{pid}", headers=alice.headers).json()
    assert stored["rom_upper_deg"][J4] == upper[J4]  # the record: for the next session


def test_an_edit_without_a_live_session_reaches_no_runtime(client, team) -> None:
    alice = team.alice
    pid = _patient(client, alice)
    _session(client, alice, pid)  # idle: no control process
    body = patient_body()
    upper = list(body["rom_upper_deg"])
    upper[J4] = 40.0
    _edit_rom(client, alice, pid, body["rom_lower_deg"], upper)
    assert _last_limits_audit(client, team.admin)["live"] == []
