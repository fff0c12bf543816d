"""Assessments with the robot through the API: a fast-clock active-ROM run on the
simulated arm (a real runtime and control process), its results, the proposal, the
therapist's acceptance (audited) and the list. Waits are bounded; nothing is timed."""

from __future__ import annotations

import time

import pytest

from app.server import Settings
from plant.human import ISOMETRIC_MAX_TORQUE, PASSIVE_ROM_DEG, TRUE_ROM_DEG

from .conftest import patient_body, tolerant_settings

URL = "/api/v1/patients/{pid}/assessments"


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    return tolerant_settings(tmp_path, database_url)


def _wait_done(client, headers, pid, aid, timeout=240.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        a = client.get(f"{URL.format(pid=pid)}/{aid}", headers=headers).json()
        # the run ends in a terminal state; a completed one's results may arrive a
        # moment before or after its state says so (the protocol's end, then the hold)
        if a["state"] in ("faulted", "aborted"):
            return a
        if a["state"] == "stopped" and a["results"] is not None:
            return a
        if a["state"] == "completed" and a["results"] is not None:
            return a
        assert time.monotonic() < deadline, f"assessment never ended: {a}"
        time.sleep(0.2)


def test_active_rom_assessment_measures_proposes_and_is_accepted(client, team) -> None:
    alice = team.alice
    r = client.post("/api/v1/patients", json=patient_body("P-ROM"), headers=alice.headers)
    pid = r.json()["id"]
    before = r.json()
    body = {"kind": "rom-active", "joints": [4, 7], "clock": "fast"}
    r = client.post(URL.format(pid=pid), json=body, headers=alice.headers)
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    assert r.json()["session_id"] and r.json()["estop_url"]
    r = client.post(f"{URL.format(pid=pid)}/{aid}/accept", json={}, headers=alice.headers)
    assert r.status_code in (200, 409)  # may have completed already on a fast host
    a = _wait_done(client, alice.headers, pid, aid)
    assert a["state"] == "completed", a
    res = a["results"]
    for j in (3, 6):  # 0-based: elbow, wrist flexion
        assert abs(res["lower_deg"][j] - TRUE_ROM_DEG[j][0]) < 5.0
        assert abs(res["upper_deg"][j] - TRUE_ROM_DEG[j][1]) < 5.0
    for j in (0, 1, 2, 4, 5):
        assert res["lower_deg"][j] is None
        # joints not assessed keep the patient's values in the proposal
        assert a["proposed_lower_deg"][j] == before["rom_lower_deg"][j]
        assert a["proposed_upper_deg"][j] == before["rom_upper_deg"][j]
    assert a["proposed_upper_deg"][3] == pytest.approx(res["upper_deg"][3], abs=1.0)
    assert a["proposed_upper_deg"][3] <= res["upper_deg"][3]  # rounded inward
    # the therapist edits the elbow's upper limit down, then accepts
    lower, upper = list(a["proposed_lower_deg"]), list(a["proposed_upper_deg"])
    upper[3] = 100.0
    r = client.post(
        f"{URL.format(pid=pid)}/{aid}/accept",
        json={"rom_lower_deg": lower, "rom_upper_deg": upper},
        headers=alice.headers,
    )
    assert r.status_code == 200, r.text
    assert r.json()["accepted_upper_deg"] == upper
    p = client.get(f"/api/v1/patients/{pid}", headers=alice.headers).json()
    assert p["rom_upper_deg"] == upper and p["rom_lower_deg"] == lower
    audit = client.get("/api/v1/audit?limit=200", headers=team.admin.headers).json()
    items = audit["items"] if isinstance(audit, dict) else audit
    actions = {e["action"] for e in items}
    assert {"assessment.start", "assessment.accept", "patient.limits"} <= actions
    acc = next(e for e in items if e["action"] == "assessment.accept")
    assert acc["detail"]["edited"] is True
    # the list
    rows = client.get(URL.format(pid=pid), headers=alice.headers).json()
    assert [x["id"] for x in rows] == [aid] and rows[0]["accepted_at"]
    # its run is no therapy session: the course of therapy does not list it
    prog = client.get(f"/api/v1/patients/{pid}/progress", headers=alice.headers).json()
    assert prog["sessions"] == []


def test_bad_requests_are_refused_in_words(client, team) -> None:
    alice = team.alice
    pid = client.post("/api/v1/patients", json=patient_body("P-BAD"), headers=alice.headers)
    pid = pid.json()["id"]
    url = URL.format(pid=pid)
    for kind in ("rom-active", "rom-passive", "strength"):
        r = client.post(url, json={"kind": kind, "joints": [4, 8]}, headers=alice.headers)
        assert r.status_code == 422
        (e,) = r.json()["detail"]
        assert e["loc"] == ["body", "joints", 1] and e["ctx"] == {"joint": 8}
        assert e["msg"] == (
            "8 is not one of the device's joints: 1 (Shoulder abduction) to 7 (Wrist flexion)"
        )
        r = client.post(url, json={"kind": kind, "joints": [4, 4]}, headers=alice.headers)
        assert r.status_code == 422
        assert r.json()["detail"][0]["msg"] == "Elbow (J4) is named twice: name each joint once"
        r = client.post(url, json={"kind": kind, "joints": []}, headers=alice.headers)
        assert r.status_code == 422 and "choose at least one joint" in r.text
    r = client.post(url, json={"kind": "balance", "joints": [4]}, headers=alice.headers)
    assert r.status_code == 422
    assert "'rom-active', 'rom-passive' or 'strength'" in r.json()["detail"][0]["msg"]
    r = client.post(url, json={"kind": "rom-active", "joints": [4]}, headers=team.bob.headers)
    assert r.status_code == 404  # another therapist's patient
    assert client.get(url, headers=alice.headers).json() == []


def _run(client, headers, pid: int, kind: str, joints: list[int]) -> dict:
    body = {"kind": kind, "joints": joints, "clock": "fast"}
    r = client.post(URL.format(pid=pid), json=body, headers=headers)
    assert r.status_code == 201, r.text
    a = _wait_done(client, headers, pid, r.json()["id"])
    assert a["state"] == "completed", a
    assert a["progress"] == 1.0 and a["kind"] == kind
    return a


def test_passive_rom_measures_the_passive_range_and_proposes_it(client, team) -> None:
    alice = team.alice
    r = client.post("/api/v1/patients", json=patient_body("P-PROM"), headers=alice.headers)
    pid = r.json()["id"]
    a = _run(client, alice.headers, pid, "rom-passive", [4])
    res = a["results"]
    assert abs(res["lower_deg"][3] - PASSIVE_ROM_DEG[3][0]) < 5.0
    assert abs(res["upper_deg"][3] - PASSIVE_ROM_DEG[3][1]) < 5.0
    assert res["lower_end"][3] == res["upper_end"][3] == "resistance"
    assert res["lower_deg"][0] is None and res["upper_end"][0] is None
    # the proposal, rounded inward; accepted, it is the patient's range
    assert a["proposed_upper_deg"][3] <= res["upper_deg"][3]
    assert a["proposed_upper_deg"][3] == pytest.approx(res["upper_deg"][3], abs=1.0)
    r = client.post(f"{URL.format(pid=pid)}/{a['id']}/accept", json={}, headers=alice.headers)
    assert r.status_code == 200, r.text
    p = client.get(f"/api/v1/patients/{pid}", headers=alice.headers).json()
    assert p["rom_upper_deg"][3] == a["proposed_upper_deg"][3]
    assert p["rom_lower_deg"][3] == a["proposed_lower_deg"][3]


def test_strength_is_measured_stored_and_not_applied_to_limits(client, team) -> None:
    alice = team.alice
    r = client.post("/api/v1/patients", json=patient_body("P-STR"), headers=alice.headers)
    pid, before = r.json()["id"], r.json()
    a = _run(client, alice.headers, pid, "strength", [4])
    res = a["results"]
    assert res["up_nm"][3] == pytest.approx(ISOMETRIC_MAX_TORQUE[3][1], rel=0.10)
    assert res["down_nm"][3] == pytest.approx(ISOMETRIC_MAX_TORQUE[3][0], rel=0.10)
    mid = 0.5 * (before["rom_lower_deg"][3] + before["rom_upper_deg"][3])  # the patient's
    assert res["pose_deg"][3] == pytest.approx(mid, abs=0.5)
    assert res["moved_deg"][3] < 1.0 and res["up_nm"][0] is None
    assert a["proposed_lower_deg"] is None and a["proposed_upper_deg"] is None
    r = client.post(f"{URL.format(pid=pid)}/{a['id']}/accept", json={}, headers=alice.headers)
    assert r.status_code == 409 and "proposes no range of motion" in r.text
    p = client.get(f"/api/v1/patients/{pid}", headers=alice.headers).json()
    assert p["rom_lower_deg"] == before["rom_lower_deg"]
    assert p["rom_upper_deg"] == before["rom_upper_deg"]
    rows = client.get(URL.format(pid=pid), headers=alice.headers).json()
    assert [x["id"] for x in rows] == [a["id"]] and rows[0]["results"] == res


def test_a_stopped_passive_rom_keeps_what_it_measured(client, team) -> None:
    """The therapist's STOP midway: the elbow's upper end was reached, its lower end
    not (real time, so that the stop comes midway): the one is kept, the other empty,
    and the proposal leaves the joint with half a range at the patient's values."""
    alice = team.alice
    r = client.post("/api/v1/patients", json=patient_body("P-STOP"), headers=alice.headers)
    pid, before = r.json()["id"], r.json()
    body = {"kind": "rom-passive", "joints": [4], "clock": "realtime"}
    r = client.post(URL.format(pid=pid), json=body, headers=alice.headers)
    assert r.status_code == 201, r.text
    aid, sid = r.json()["id"], r.json()["session_id"]
    deadline = time.monotonic() + 120.0
    while True:  # until the sweep up met the patient (the sweep down takes ~6 s more)
        a = client.get(f"{URL.format(pid=pid)}/{aid}", headers=alice.headers).json()
        if a["results"] and a["results"]["upper_end"][3]:
            break
        assert a["state"] not in ("completed", "stopped", "faulted", "aborted"), a
        assert time.monotonic() < deadline, a
        time.sleep(0.1)
    assert a["instruction"].startswith("Relax your elbow: the robot")
    r = client.post(f"/api/v1/sessions/{sid}/stop", headers=alice.headers)
    assert r.status_code == 200, r.text
    a = _wait_done(client, alice.headers, pid, aid)
    assert a["state"] == "stopped", a
    res = a["results"]
    assert abs(res["upper_deg"][3] - PASSIVE_ROM_DEG[3][1]) < 5.0
    assert res["lower_deg"][3] is None and res["lower_end"][3] is None
    assert a["proposed_upper_deg"][3] == before["rom_upper_deg"][3]


def test_migration_0006_goes_up_and_down(database_url) -> None:
    from sqlalchemy import inspect

    from app.server import migrate
    from app.server.db import make_engine

    migrate.upgrade(database_url)
    engine = make_engine(database_url)
    assert "assessments" in inspect(engine).get_table_names()
    migrate.downgrade(database_url, "0005")
    assert "assessments" not in inspect(engine).get_table_names()
    migrate.upgrade(database_url)
    assert "assessments" in inspect(engine).get_table_names()
    engine.dispose()


@pytest.mark.parametrize(
    ("phase", "words"),
    [
        (
            {"joint": 3, "direction": 1, "action": "passive"},
            "Relax your elbow: the robot moves it slowly up (+)",
        ),
        (
            {"joint": 1, "direction": -1, "action": "passive"},
            "Relax your shoulder: the robot moves it slowly down (−) (Shoulder flexion)",
        ),
        (
            {"joint": 3, "direction": 1, "action": "return"},
            "Relax your elbow: the robot brings it back",
        ),
        (
            {"joint": 6, "direction": 0, "action": "position"},
            "Relax your wrist: the robot moves it to the test position (Wrist flexion)",
        ),
        ({"joint": 3, "direction": 1, "action": "push"}, "Elbow: push up as hard as you can"),
        ({"joint": 3, "direction": -1, "action": "push"}, "Elbow: push down as hard as you can"),
        ({"joint": 3, "direction": 0, "action": "rest"}, "Elbow: rest"),
        ({"joint": 3, "direction": 1}, "Elbow: move as far as you can, up (+)"),  # active ROM
        ({"joint": 3, "direction": 0}, "Elbow: rest"),
    ],
)
def test_each_phase_is_said_in_words(phase, words) -> None:
    from app.server.routers.assessments import _instruction

    assert _instruction(phase) == words
