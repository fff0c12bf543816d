"""Exercises: the library, custom waypoints (JSON and CSV), ownership, per-patient checks.

Expected values are computed here independently of the server where possible: the
min-jerk formula for the elbow exercise, radians of degrees, the waypoints a spline
must pass through, the first time the elbow crosses a patient's limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from sqlalchemy import func, select

from app.server import exercises as service
from app.server.models import Exercise, TherapySession
from control.references import Limits
from control.trajectories import EXERCISES, make_exercise

from .conftest import patient_body

EXERCISES_URL = "/api/v1/exercises"
PATIENTS = "/api/v1/patients"
CLINICAL = [k for k, spec in EXERCISES.items() if spec.dof == 7]
REST = [0.0, 0.0, 0.0, 90.0, 0.0, 0.0, 0.0]  # [deg]
CSV_HEADER = "t,q1,q2,q3,q4,q5,q6,q7"


def _pose(**joints: float) -> list[float]:
    """REST with ``J<k>=deg`` overrides (degrees)."""
    q = list(REST)
    for key, value in joints.items():
        q[int(key[1:]) - 1] = value
    return q


def _reach(name: str = "reach", **changes) -> dict:
    """A gentle 6 s reach and return (degrees), well inside the device limits."""
    body = {
        "name": name,
        "units": "deg",
        "waypoints": [
            {"t": 0.0, "q": _pose()},
            {"t": 3.0, "q": _pose(J1=30, J2=40, J4=60)},
            {"t": 6.0, "q": _pose()},
        ],
    }
    body.update(changes)
    return body


def _create(client, actor, body=None) -> dict:
    r = client.post(EXERCISES_URL, json=body or _reach(), headers=actor.headers)
    assert r.status_code == 201, r.text
    return r.json()


def _upload(client, actor, text, units="deg", name="from csv", **form):
    return client.post(
        f"{EXERCISES_URL}/upload",
        files={"file": ("waypoints.csv", text.encode() if isinstance(text, str) else text)},
        data={"name": name, "units": units, **form} if units else {"name": name, **form},
        headers=actor.headers,
    )


def _csv(rows, header=CSV_HEADER) -> str:
    return header + "\n" + "\n".join(",".join(f"{v:g}" for v in row) for row in rows) + "\n"


def _messages(r) -> list[str]:
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    return [e["msg"] for e in detail] if isinstance(detail, list) else [detail]


def _stored(app) -> int:
    with app.state.sessionmaker() as s:
        return s.scalar(select(func.count()).select_from(Exercise)) or 0


def _patient(client, actor, code="P-1", **changes) -> int:
    r = client.post(PATIENTS, json=patient_body(code, **changes), headers=actor.headers)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _validate(client, actor, exercise_id, patient_id, **query):
    params = {"patient_id": patient_id, **query}
    return client.post(
        f"{EXERCISES_URL}/{exercise_id}/validate", params=params, headers=actor.headers
    )


FULL_ROM = {  # the device's own range of motion
    "rom_lower_deg": [-45, -30, -85, 0, -85, -30, -50],
    "rom_upper_deg": [120, 140, 75, 120, 85, 20, 60],
}

# ------------------------------------------------------------------------ library


def test_the_list_is_the_clinical_library_then_the_callers_own(client, team):
    r = client.get(EXERCISES_URL, headers=team.alice.headers)
    assert r.status_code == 200
    items = r.json()["items"]
    assert [e["id"] for e in items] == CLINICAL and r.json()["total"] == len(CLINICAL) == 8
    assert "seed-2dof-steps" not in {e["id"] for e in items}
    for e in items:
        spec = EXERCISES[e["id"]]
        assert (e["kind"], e["dof"], e["name"], e["owner_id"]) == ("builtin", 7, spec.name, None)
        assert e["duration_s"] == spec.default_duration
        assert max(e["peak_speed_rad_s"]) <= math.radians(45.0) + 1e-6  # plant.md's cap
        assert len(e["peak_torque_nm"]) == 7 and e["repeatable"] is True
    elbow = items[0]
    # min-jerk 10° → 100° in 5 s peaks at 1.875 · 90° / 5 s on J4 only
    assert elbow["peak_speed_rad_s"][3] == pytest.approx(math.radians(1.875 * 90 / 5), rel=1e-4)
    assert elbow["peak_speed_rad_s"][:3] == [0, 0, 0]

    mine = _create(client, team.alice, _reach("alice's reach"))
    theirs = _create(client, team.bob, _reach("bob's reach"))
    for actor, expected in ((team.alice, [mine]), (team.bob, [theirs])):
        page = client.get(EXERCISES_URL, headers=actor.headers).json()
        assert [e["id"] for e in page["items"]] == CLINICAL + [e["id"] for e in expected]
        assert page["total"] == 9
    page = client.get(f"{EXERCISES_URL}?limit=3&offset=7", headers=team.admin.headers).json()
    assert [e["id"] for e in page["items"]] == ["cartesian-square", mine["id"], theirs["id"]]
    assert page["total"] == 10 and page["items"][1]["kind"] == "custom"
    page = client.get(f"{EXERCISES_URL}?limit=1&offset=9", headers=team.admin.headers).json()
    assert [e["id"] for e in page["items"]] == [theirs["id"]]
    assert client.get(EXERCISES_URL).status_code == 401


def test_a_built_in_comes_with_a_bounded_preview(client, team):
    r = client.get(f"{EXERCISES_URL}/elbow-flexion", headers=team.alice.headers)
    assert r.status_code == 200
    e = r.json()
    assert (e["kind"], e["waypoints"], e["bc"]) == ("builtin", None, None)
    p = e["preview"]
    assert p["dt_s"] == pytest.approx(0.02) and len(p["t"]) == len(p["q"]) == 501
    assert (p["t"][0], p["t"][-1]) == (0.0, 10.0)
    assert all(len(row) == 7 for row in p["q"])
    q = np.array(p["q"])
    assert q[0, 3] == pytest.approx(math.radians(10), abs=1e-6)  # extended
    assert q[250, 3] == pytest.approx(math.radians(100), abs=1e-6)  # flexed at t = 5 s
    tau = 0.1  # on the way up: 10° + 90° · (10τ³ − 15τ⁴ + 6τ⁵) at t = 0.5 s (index 25)
    assert q[25, 3] == pytest.approx(
        math.radians(10 + 90 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)), abs=1e-6
    )
    assert np.allclose(q[:, [0, 1, 2, 4, 5, 6]], 0.0)

    long = _create(
        client,
        team.alice,
        _reach(
            waypoints=[
                {"t": 0, "q": _pose()},
                {"t": 30, "q": _pose(J4=45)},
                {"t": 60, "q": _pose()},
            ]
        ),
    )
    assert long["duration_s"] == 60.0
    assert len(long["preview"]["t"]) == service.MAX_PREVIEW_SAMPLES < 60 * 50
    assert long["preview"]["t"][-1] == 60.0


def test_unknown_and_non_clinical_ids_are_404(client, team):
    r = client.get(f"{EXERCISES_URL}/seed-2dof-steps", headers=team.alice.headers)
    assert r.status_code == 404 and "2-DoF" in r.json()["detail"]
    for bad in ("no-such-exercise", "custom-000000000000"):
        r = client.get(f"{EXERCISES_URL}/{bad}", headers=team.alice.headers)
        assert r.status_code == 404 and r.json()["detail"] == f"exercise {bad!r} not found"
    assert (
        client.get(f"{EXERCISES_URL}/Elbow_Flexion", headers=team.alice.headers).status_code == 422
    )


# ------------------------------------------------------------------ custom: happy


def test_a_custom_exercise_from_json_is_stored_checked_and_audited(client, team, app):
    e = _create(client, team.alice)
    assert e["id"].startswith("custom-") and len(e["id"]) == len("custom-") + 12
    assert (e["kind"], e["owner_id"], e["units"], e["bc"]) == (
        "custom",
        team.alice.id,
        "deg",
        "clamped",
    )
    assert e["waypoints"] == _reach()["waypoints"]  # as given, in degrees
    assert e["duration_s"] == 6.0 and e["repeatable"] is True  # symmetric: a closed cycle
    t, q = np.array(e["preview"]["t"]), np.array(e["preview"]["q"])
    for w in _reach()["waypoints"]:  # the spline passes through every waypoint
        k = int(np.argmin(np.abs(t - w["t"])))
        assert t[k] == pytest.approx(w["t"]) and np.allclose(q[k], np.radians(w["q"]), atol=1e-6)
    assert client.get(f"{EXERCISES_URL}/{e['id']}", headers=team.alice.headers).json() == e

    in_radians = _reach(
        "same, in rad",
        units="rad",
        waypoints=[{"t": w["t"], "q": list(np.radians(w["q"]))} for w in _reach()["waypoints"]],
    )
    same = _create(client, team.alice, in_radians)
    assert np.allclose(same["preview"]["q"], e["preview"]["q"], atol=2e-6)
    assert same["peak_speed_rad_s"] == pytest.approx(e["peak_speed_rad_s"], abs=1e-5)
    assert _stored(app) == 2

    entries = client.get("/api/v1/audit", headers=team.admin.headers).json()["items"]
    created = [x for x in entries if x["target"] == f"exercise:{e['id']}"]
    assert [(x["action"], x["user_id"]) for x in created] == [("exercise.create", team.alice.id)]
    assert created[0]["detail"]["waypoints"] == 3 and created[0]["detail"]["source"] == "json"


def test_a_custom_exercise_from_csv(client, team, app):
    rows = [[w["t"], *w["q"]] for w in _reach()["waypoints"]]
    text = "\ufeff# reach and return, degrees\r\n" + _csv(rows).replace("\n", "\r\n") + "\r\n\r\n"
    r = _upload(client, team.alice, text, units="deg", name="csv reach", bc="natural")
    assert r.status_code == 201, r.text
    e = r.json()
    assert (e["name"], e["units"], e["bc"], e["kind"]) == ("csv reach", "deg", "natural", "custom")
    assert e["waypoints"] == _reach()["waypoints"]
    json_twin = _create(client, team.alice, _reach(bc="natural"))
    assert e["preview"] == json_twin["preview"]  # the same spline, whichever the format
    # radians, upper-case header with spaces, natural vs clamped differ
    text = _csv(np.column_stack([[0, 3, 6], np.radians([r[1:] for r in rows])]).tolist())
    r = _upload(client, team.alice, text.replace(CSV_HEADER, "T, Q1,Q2,Q3,Q4,Q5,Q6,Q7"), "rad")
    assert r.status_code == 201, r.text
    clamped = r.json()
    assert clamped["bc"] == "clamped" and clamped["preview"] != e["preview"]
    assert _stored(app) == 3
    audit = client.get("/api/v1/audit", headers=team.admin.headers).json()["items"]
    assert {x["detail"]["source"] for x in audit if x["action"] == "exercise.create"} == {
        "csv",
        "json",
    }


# --------------------------------------------------------------- custom: refused


def _waypoints(*pairs) -> list[dict]:
    return [{"t": t, "q": q} for t, q in pairs]


BAD_JSON = [
    # (waypoints, words every one of which some message must contain)
    (_waypoints((0, _pose())), ["at least 2 waypoints"]),
    (
        _waypoints((0, _pose()), (2, _pose(J4=60)), (2, _pose())),
        ["waypoints[2]", "increase strictly"],
    ),
    (
        _waypoints((0, _pose()), (3, _pose(J4=60)), (1, _pose())),
        ["waypoints[2]", "increase strictly"],
    ),
    (_waypoints((1, _pose()), (3, _pose(J4=60))), ["waypoints[0]", "t = 0"]),
    (_waypoints((0, _pose()), (3, REST[:6])), ["waypoints[1]", "expected 7", "got 6"]),
    (_waypoints((0, _pose()), (3, [*REST, 0.0])), ["waypoints[1]", "expected 7", "got 8"]),
    (_waypoints((0, _pose()), (700, _pose(J4=60))), ["at most 600 s"]),
    (
        _waypoints((0, _pose()), (3, _pose(J4=130)), (6, _pose())),
        ["waypoints[1] (t = 3 s): Elbow: 130° is past the device's limit of 120°"],
    ),
    (
        _waypoints((0, _pose()), (3, _pose(J2=-40)), (6, _pose())),
        ["waypoints[1] (t = 3 s): Shoulder flexion: -40° is past the device's limit of -30°"],
    ),
    (  # J1 60° out and back in 1 s: far beyond 90°/s (and the 72°/s a plan may reach)
        _waypoints((0, _pose()), (0.5, _pose(J1=60)), (1, _pose())),
        ["Shoulder abduction: the exercise would move at up to", "at most 72.0°/s", "from "],
    ),
    (  # J4 ±20° in 0.5 s: 60°/s is fine, 480°/s² is over the 360°/s² cap
        _waypoints((0, _pose()), (0.5, _pose(J4=110)), (1, _pose())),
        ["Elbow: the exercise accelerates at up to 480°/s²", "acceleration limit of 360°/s²"],
    ),
    (  # waypoints inside, but the spline overshoots J4's 120° stop between them
        _waypoints((0, _pose(J4=30)), (4, _pose(J4=118)), (5, _pose(J4=119)), (9, _pose(J4=30))),
        ["Elbow: the exercise reaches 120.", "past the device's limit of 120° (at "],
    ),
]


@pytest.mark.parametrize(("waypoints", "words"), BAD_JSON)
def test_bad_waypoints_are_422_and_nothing_is_stored(client, team, app, waypoints, words):
    r = client.post(EXERCISES_URL, json=_reach(waypoints=waypoints), headers=team.alice.headers)
    messages = _messages(r)
    assert any(all(w in m for w in words) for m in messages), messages
    assert _stored(app) == 0


@pytest.mark.parametrize(
    ("raw", "loc"),
    [
        ('{"t": 3, "q": [0, 0, 0, NaN, 0, 0, 0]}', ["body", "waypoints", 1, "q", 3]),
        ('{"t": Infinity, "q": [0, 0, 0, 90, 0, 0, 0]}', ["body", "waypoints", 1, "t"]),
        ('{"t": 3, "q": [0, 0, 0, "x", 0, 0, 0]}', ["body", "waypoints", 1, "q", 3]),
        ('{"t": 3, "q": [0, 0, 0, 90, 0, 0, 0], "v": 1}', ["body", "waypoints", 1, "v"]),
    ],
)
def test_malformed_json_is_422_naming_the_field(client, team, app, raw, loc):
    text = '{"name": "x", "waypoints": [{"t": 0, "q": [0, 0, 0, 1.5, 0, 0, 0]}, ' + raw + "]}"
    r = client.post(
        EXERCISES_URL,
        content=text.encode(),
        headers={**team.alice.headers, "Content-Type": "application/json"},
    )
    assert r.status_code == 422, r.text
    assert loc in [e["loc"] for e in r.json()["detail"]]
    assert _stored(app) == 0


@pytest.mark.parametrize(
    "changes",
    [{"units": "grad"}, {"bc": "periodic"}, {"name": ""}, {"name": "a\u0000b"}, {"colour": 1}],
)
def test_bad_fields_are_422(client, team, app, changes):
    r = client.post(EXERCISES_URL, json=_reach(**changes), headers=team.alice.headers)
    assert r.status_code == 422 and _stored(app) == 0


def test_the_device_torque_of_the_robot_alone_is_checked(client, team, app, monkeypatch):
    """Under the velocity and acceleration caps the robot alone cannot reach its torque
    limits, so lower J2's to 10 N·m: raising the straight arm (J2 90°) then breaks it."""
    real = service.device_check_limits

    def weaker(robot):
        lim = real(robot)
        effort = lim.effort.copy()
        effort[1] = 10.0
        return Limits(lim.lower, lim.upper, lim.velocity, lim.acceleration, effort)

    monkeypatch.setattr(service, "device_check_limits", weaker)
    monkeypatch.setattr(service.workers, "run", lambda fn, *a: fn(*a))  # inline: patched here
    raise_arm = _waypoints((0, _pose(J4=10)), (5, _pose(J2=90, J4=10)), (10, _pose(J4=10)))
    r = client.post(EXERCISES_URL, json=_reach(waypoints=raise_arm), headers=team.alice.headers)
    assert any(
        "Shoulder flexion: the exercise needs up to" in m and "torque limit of 10 N·m" in m
        for m in _messages(r)
    )
    assert _stored(app) == 0
    monkeypatch.setattr(service, "device_check_limits", real)
    _create(client, team.alice, _reach(waypoints=raise_arm))  # the real limits pass it
    assert _stored(app) == 1


GOOD_ROWS = [[w["t"], *w["q"]] for w in _reach()["waypoints"]]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (_csv(GOOD_ROWS, header="time,q1,q2,q3,q4,q5,q6,q7"), ["line 1", "header"]),
        (_csv(GOOD_ROWS, header="t,q1,q2,q3,q4,q5,q6"), ["line 1", "header"]),
        (CSV_HEADER + "\n0,0,0,0,90,0,0,0\n3,30,40,0,60,0,0\n", ["line 3", "expected 8", "got 7"]),
        (CSV_HEADER + "\n0,0,0,0,90,0,0,0\n3,30,40,0,60,0,0,0,1\n", ["line 3", "got 9"]),
        (CSV_HEADER + "\n0,0,0,0,90,0,0,0\n3,30,40,0,nan,0,0,0\n", ["line 3", "q4"]),
        (CSV_HEADER + "\n0,0,0,0,90,0,0,0\n3,30,inf,0,60,0,0,0\n", ["line 3", "q2"]),
        (CSV_HEADER + "\n0,0,0,0,90,0,0,0\n3,30,40,0,sixty,0,0,0\n", ["line 3", "q4"]),
        (CSV_HEADER + "\n0,0,0,0,90,0,0,0\n3,30,40,0,,0,0,0\n", ["line 3", "q4"]),
        (CSV_HEADER + "\n0,0,0,0,90,0,0,0\n3,30,1e999,0,60,0,0,0\n", ["line 3", "too large"]),
        (  # comments and blank lines count in the line numbers
            "# a comment\n\n" + CSV_HEADER + "\n0,0,0,0,90,0,0,0\n\n# pause\n3,30;40,0,60,0,0,0\n",
            ["line 7"],
        ),
        (
            _csv([GOOD_ROWS[0], [3, *_pose(J4=125)], GOOD_ROWS[2]]),
            ["line 3 (t = 3 s): Elbow: 125° is past the device's limit of 120°"],
        ),
        (_csv([GOOD_ROWS[0], GOOD_ROWS[1], [3, *REST]]), ["line 4", "increase strictly"]),
        (_csv([GOOD_ROWS[0]]), ["at least 2 waypoints"]),
        (_csv([[0.5, *REST], [3, *REST]]), ["line 2", "t = 0"]),
        ("", ["empty"]),
        ("# only a comment\n\n", ["empty"]),
        (b"t,q1,q2,q3,q4,q5,q6,q7\n0,\xff\n", ["UTF-8"]),
    ],
)
def test_bad_csv_is_422_naming_the_line(client, team, app, text, words):
    messages = _messages(_upload(client, team.alice, text))
    assert any(all(w in m for w in words) for m in messages), messages
    assert _stored(app) == 0


def test_csv_upload_needs_its_units_and_a_bounded_file(client, team, app):
    r = _upload(client, team.alice, _csv(GOOD_ROWS), units=None)
    assert r.status_code == 422 and ["body", "units"] in [e["loc"] for e in r.json()["detail"]]
    r = _upload(client, team.alice, _csv(GOOD_ROWS), units="grad")
    assert r.status_code == 422
    big = CSV_HEADER + "\n" + "# padding\n" * (service.MAX_CSV_BYTES // 10 + 1)
    r = _upload(client, team.alice, big)
    assert r.status_code == 413 and "larger than" in r.json()["detail"]
    assert _stored(app) == 0
    # the same file in the units it was written in is fine
    assert _upload(client, team.alice, _csv(GOOD_ROWS), units="deg").status_code == 201


# ------------------------------------------------------------- ownership, delete


def test_another_therapists_custom_exercise_is_404(client, team, app):
    e = _create(client, team.alice)
    url = f"{EXERCISES_URL}/{e['id']}"
    bobs_patient = _patient(client, team.bob, "BOB-1")
    expected = {"detail": f"exercise {e['id']!r} not found"}
    for r in (
        client.get(url, headers=team.bob.headers),
        client.delete(url, headers=team.bob.headers),
        _validate(client, team.bob, e["id"], bobs_patient),
    ):
        assert r.status_code == 404 and r.json() == expected
    assert e["id"] not in {
        x["id"] for x in client.get(EXERCISES_URL, headers=team.bob.headers).json()["items"]
    }
    assert client.get(url, headers=team.admin.headers).status_code == 200
    assert client.get(url, headers=team.alice.headers).json() == e  # untouched
    assert _stored(app) == 1

    assert client.delete(url, headers=team.alice.headers).status_code == 204
    assert client.get(url, headers=team.alice.headers).status_code == 404
    assert _stored(app) == 0
    entries = client.get("/api/v1/audit", headers=team.admin.headers).json()["items"]
    assert [x["action"] for x in reversed(entries) if x["target"] == f"exercise:{e['id']}"] == [
        "exercise.create",
        "exercise.delete",
    ]


def test_built_ins_cannot_be_deleted(client, team):
    for actor in (team.alice, team.admin):
        r = client.delete(f"{EXERCISES_URL}/elbow-flexion", headers=actor.headers)
        assert r.status_code == 403 and "built in" in r.json()["detail"]
    assert (
        client.get(f"{EXERCISES_URL}/elbow-flexion", headers=team.alice.headers).status_code == 200
    )


def test_an_exercise_in_a_sessions_plan_is_kept(client, team, app):
    used, unused = _create(client, team.alice), _create(client, team.alice)
    patient = _patient(client, team.alice)
    with app.state.sessionmaker() as s:
        s.add(
            TherapySession(
                patient_id=patient,
                therapist_id=team.alice.id,
                mode="passive",
                exercises=[
                    {"exercise_id": "elbow-flexion", "repetitions": 2, "speed": 1.0},
                    {"exercise_id": used["id"], "repetitions": 1, "speed": 0.5},
                ],
                controller="rbf-ftsmc-pp",
                plant={"kind": "sim"},
                clock="fast",
            )
        )
        s.commit()
    r = client.delete(f"{EXERCISES_URL}/{used['id']}", headers=team.alice.headers)
    assert r.status_code == 409 and "1 session" in r.json()["detail"]
    assert (
        client.delete(f"{EXERCISES_URL}/{unused['id']}", headers=team.alice.headers).status_code
        == 204
    )
    assert _stored(app) == 1


# ---------------------------------------------------------------- per patient


def _elbow_crossing(limit_deg: float) -> float:
    """When min-jerk 10° → 100° in 5 s first reaches ``limit_deg`` [s] (bisection)."""
    lo, hi = 0.0, 1.0
    target = (limit_deg - 10) / 90
    for _ in range(60):
        mid = (lo + hi) / 2
        s = 10 * mid**3 - 15 * mid**4 + 6 * mid**5
        lo, hi = (mid, hi) if s < target else (lo, mid)
    return 5 * lo


def test_validate_against_a_patient_whose_range_of_motion_excludes_it(client, team):
    upper = list(FULL_ROM["rom_upper_deg"])
    upper[3] = 60.0  # elbow 0..60°
    stiff = _patient(
        client, team.alice, "STIFF", rom_lower_deg=FULL_ROM["rom_lower_deg"], rom_upper_deg=upper
    )
    r = _validate(client, team.alice, "elbow-flexion", stiff)
    assert r.status_code == 200
    v = r.json()
    assert v["ok"] is False and (v["exercise_id"], v["patient_id"]) == ("elbow-flexion", stiff)
    assert [(x["joint"], x["limit"]) for x in v["violations"]] == [(4, "upper position")]
    x = v["violations"][0]
    assert x["message"].startswith("Elbow: the exercise reaches 60.")
    assert "past the patient's limit of 60° (at " in x["message"]
    assert x["bound"] == pytest.approx(math.radians(60)) and x["value"] > x["bound"]
    assert x["unit"] == "rad"
    assert _elbow_crossing(60) <= x["t"] <= _elbow_crossing(60) + service.VALIDATION_DT + 1e-9

    # half speed, three times: one cycle's samples, so the first crossing is at 2 t
    slow = _validate(client, team.alice, "elbow-flexion", stiff, speed=0.5, repetitions=3).json()
    assert slow["duration_s"] == 60.0 and slow["ok"] is False
    assert slow["violations"][0]["t"] == pytest.approx(2 * x["t"], abs=1e-9)

    free = _patient(client, team.alice, "FREE", **FULL_ROM)
    r = _validate(client, team.alice, "elbow-flexion", free)
    assert r.status_code == 200 and r.json()["ok"] is True and r.json()["violations"] == []
    lower = list(FULL_ROM["rom_lower_deg"])
    lower[3] = 20.0  # cannot extend the elbow below 20°: the exercise starts at 10°
    bent = _patient(
        client, team.alice, "BENT", rom_lower_deg=lower, rom_upper_deg=FULL_ROM["rom_upper_deg"]
    )
    v = _validate(client, team.alice, "elbow-flexion", bent).json()
    assert [(x["joint"], x["limit"], x["t"]) for x in v["violations"]] == [
        (4, "lower position", 0.0)
    ]


def test_validate_a_custom_exercise_for_a_patient(client, team):
    e = _create(client, team.alice)  # J4 90° → 60° → 90°, J2 up to 40°
    upper = list(FULL_ROM["rom_upper_deg"])
    upper[1] = 30.0  # shoulder flexion up to 30°
    p = _patient(
        client, team.alice, "SHOULDER", rom_lower_deg=FULL_ROM["rom_lower_deg"], rom_upper_deg=upper
    )
    v = _validate(client, team.alice, e["id"], p).json()
    assert v["ok"] is False and {(x["joint"], x["limit"]) for x in v["violations"]} == {
        (2, "upper position")
    }
    free = _patient(client, team.alice, "FREE", **FULL_ROM)
    assert _validate(client, team.alice, e["id"], free).json()["ok"] is True


def test_a_heavy_patients_arm_breaks_the_shoulder_torque(client, team):
    light = _patient(client, team.alice, "LIGHT", height_m=1.75, mass_kg=70.0, **FULL_ROM)
    heavy = _patient(client, team.alice, "HEAVY", height_m=2.0, mass_kg=150.0, **FULL_ROM)
    ok = _validate(client, team.alice, "shoulder-flexion", light).json()
    assert ok["ok"] is True
    v = _validate(client, team.alice, "shoulder-flexion", heavy).json()
    assert v["ok"] is False
    assert [(x["joint"], x["limit"]) for x in v["violations"]] == [(2, "torque")]
    x = v["violations"][0]
    assert (
        x["bound"] == 40.0
        and x["value"] > 40.0
        and "Shoulder flexion: the exercise needs up to 40." in x["message"]
    )
    # the arm is what makes the difference: the robot alone stays far below
    alone = next(
        e
        for e in client.get(EXERCISES_URL, headers=team.alice.headers).json()["items"]
        if e["id"] == "shoulder-flexion"
    )
    assert alone["peak_torque_nm"][1] < ok["peak_torque_nm"][1] < 40.0 < v["peak_torque_nm"][1]


def test_validate_checks_speed_repetitions_and_access(client, team):
    p = _patient(client, team.alice, "P-9", **FULL_ROM)
    for query in (
        {"speed": 0},
        {"speed": -1},
        {"speed": 4.5},
        {"repetitions": 0},
        {"repetitions": 10**6},
    ):
        r = _validate(client, team.alice, "elbow-flexion", p, **query)
        assert r.status_code == 422, query
    fast = _validate(client, team.alice, "elbow-flexion", p, speed=2, repetitions=3).json()
    assert fast["duration_s"] == 15.0 and fast["ok"] is True
    assert fast["peak_speed_rad_s"][3] == pytest.approx(2 * math.radians(1.875 * 90 / 5), rel=1e-4)
    # at 4× the elbow peaks at 135°/s, over the device's 90°/s
    v = _validate(client, team.alice, "elbow-flexion", p, speed=4).json()
    assert v["ok"] is False and (4, "velocity") in {
        (x["joint"], x["limit"]) for x in v["violations"]
    }

    one_way = _create(
        client, team.alice, _reach(waypoints=_waypoints((0, _pose()), (4, _pose(J4=45))))
    )
    assert one_way["repeatable"] is False
    assert _validate(client, team.alice, one_way["id"], p).json()["ok"] is True
    r = _validate(client, team.alice, one_way["id"], p, repetitions=2)
    assert r.status_code == 422 and "cannot be repeated" in r.json()["detail"]

    bobs = _patient(client, team.bob, "BOB-9")
    for patient_id in (bobs, 99999):
        r = _validate(client, team.alice, "elbow-flexion", patient_id)
        assert r.status_code == 404 and r.json() == {"detail": f"patient {patient_id} not found"}
    assert _validate(client, team.admin, "elbow-flexion", bobs).status_code == 200
    r = client.post(f"{EXERCISES_URL}/elbow-flexion/validate", headers=team.alice.headers)
    assert r.status_code == 422  # patient_id is required


def test_built_in_figures_match_the_library(client, team):
    """Independent of the server's cache: the library's own trajectories and peaks."""
    from plant import load_robot

    robot = load_robot("ets-marse")
    items = {
        e["id"]: e for e in client.get(EXERCISES_URL, headers=team.alice.headers).json()["items"]
    }
    for exercise_id in CLINICAL:
        traj = make_exercise(exercise_id, robot)
        assert items[exercise_id]["duration_s"] == pytest.approx(traj.duration)
        assert items[exercise_id]["peak_speed_rad_s"] == pytest.approx(
            traj.peak_speed(service.VALIDATION_DT), abs=1e-6
        )


def test_a_slower_exercise_is_checked_on_the_same_samples(client, team, monkeypatch):
    """Slowing down stretches the clock; the check keeps the cycle's own grid (so the
    work does not grow as the speed falls, and no sample of the cycle is skipped)."""
    p = _patient(client, team.alice, "P-10", **FULL_ROM)
    seen = []
    real = service.validate_reference

    def spy(traj, limits, model=None, dt=0.005):
        seen.append((traj.duration, dt, traj.grid(dt).size))
        return real(traj, limits, model, dt)

    monkeypatch.setattr(service, "validate_reference", spy)
    monkeypatch.setattr(service.workers, "run", lambda fn, *a: fn(*a))  # inline: spied here
    for speed in (1.0, 0.25, 2.0):
        assert _validate(client, team.alice, "elbow-flexion", p, speed=speed).status_code == 200
    (d1, dt1, n1), (d2, dt2, n2), (d3, dt3, n3) = seen
    assert (d1, d2, d3) == (10.0, 40.0, 5.0)
    assert n1 == n2 == 2001 and dt2 == pytest.approx(4 * dt1)
    assert dt3 == dt1 and n3 == 1001  # faster: never a coarser grid than 5 ms
