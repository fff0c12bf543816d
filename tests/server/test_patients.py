"""Patients: ownership, validation against the device limits, conflicts and the audit."""

from __future__ import annotations

import pytest

from app.server.models import TherapySession
from app.server.validation import device_limits

from .conftest import patient_body

PATIENTS = "/api/v1/patients"


def _create(client, actor, **changes) -> dict:
    r = client.post(PATIENTS, json=patient_body(**changes), headers=actor.headers)
    assert r.status_code == 201, r.text
    return r.json()


def _errors(r) -> dict:
    """``{"field" or "field[i]": msg}`` from a 422."""
    assert r.status_code == 422, r.text
    out = {}
    for e in r.json()["detail"]:
        loc = [str(x) for x in e["loc"][1:]]
        out[loc[0] + "".join(f"[{x}]" for x in loc[1:])] = e["msg"]
    return out


def test_create_read_update_delete(client, team):
    p = _create(client, team.alice, notes="left-side neglect, go slowly")
    assert p["therapist_id"] == team.alice.id and p["rom_upper_deg"][3] == 110.0
    url = f"{PATIENTS}/{p['id']}"
    assert client.get(url, headers=team.alice.headers).json() == p
    r = client.patch(url, json={"mass_kg": 72.5, "upper_arm_m": 0.31}, headers=team.alice.headers)
    assert r.status_code == 200
    assert (r.json()["mass_kg"], r.json()["upper_arm_m"], r.json()["code"]) == (72.5, 0.31, "P-001")
    r = client.patch(url, json={"upper_arm_m": None}, headers=team.alice.headers)
    assert r.status_code == 200 and r.json()["upper_arm_m"] is None
    assert client.delete(url, headers=team.alice.headers).status_code == 204
    assert client.get(url, headers=team.alice.headers).status_code == 404


def test_without_a_range_of_motion_the_device_limits_apply(client, team):
    body = patient_body()
    del body["rom_lower_deg"], body["rom_upper_deg"]
    r = client.post(PATIENTS, json=body, headers=team.alice.headers)
    lim = device_limits()
    assert r.status_code == 201
    assert r.json()["rom_lower_deg"] == list(lim.lower_deg) == [-45, -30, -85, 0, -85, -30, -50]
    assert r.json()["rom_upper_deg"] == list(lim.upper_deg) == [120, 140, 75, 120, 85, 20, 60]


def test_a_therapist_cannot_see_another_therapists_patient(client, team):
    theirs = _create(client, team.bob, code="BOB-1")
    mine = _create(client, team.alice, code="ALICE-1")
    url = f"{PATIENTS}/{theirs['id']}"
    for r in (
        client.get(url, headers=team.alice.headers),
        client.patch(url, json={"notes": "x"}, headers=team.alice.headers),
        client.delete(url, headers=team.alice.headers),
    ):
        assert r.status_code == 404
        assert r.json()["detail"] == f"patient {theirs['id']} not found"
    # exactly what a patient that does not exist answers
    assert client.get(f"{PATIENTS}/99999", headers=team.alice.headers).json() == {
        "detail": "patient 99999 not found"
    }
    listed = client.get(PATIENTS, headers=team.alice.headers).json()
    assert [p["code"] for p in listed["items"]] == ["ALICE-1"] and listed["total"] == 1
    assert client.get(url, headers=team.bob.headers).json()["notes"] == ""  # untouched
    admin_list = client.get(PATIENTS, headers=team.admin.headers).json()
    assert sorted(p["code"] for p in admin_list["items"]) == ["ALICE-1", "BOB-1"]
    assert client.get(f"{PATIENTS}/{mine['id']}", headers=team.admin.headers).status_code == 200


def test_only_admins_give_a_patient_to_someone_else(client, team):
    r = client.post(
        PATIENTS, json=patient_body(therapist_id=team.bob.id), headers=team.alice.headers
    )
    assert r.status_code == 403
    p = _create(client, team.admin, therapist_id=team.bob.id)
    assert p["therapist_id"] == team.bob.id
    assert client.get(f"{PATIENTS}/{p['id']}", headers=team.bob.headers).status_code == 200
    r = client.patch(
        f"{PATIENTS}/{p['id']}", json={"therapist_id": team.alice.id}, headers=team.bob.headers
    )
    assert r.status_code == 403
    r = client.patch(
        f"{PATIENTS}/{p['id']}", json={"therapist_id": 4242}, headers=team.admin.headers
    )
    assert _errors(r) == {"therapist_id": "no active user with id 4242"}
    r = client.patch(
        f"{PATIENTS}/{p['id']}", json={"therapist_id": team.alice.id}, headers=team.admin.headers
    )
    assert r.status_code == 200
    assert client.get(f"{PATIENTS}/{p['id']}", headers=team.bob.headers).status_code == 404
    assert client.get(f"{PATIENTS}/{p['id']}", headers=team.alice.headers).status_code == 200


BAD = [
    # (changes, {field: words that the message must contain})
    (
        {"rom_upper_deg": [100, 150, 60, 110, 70, 15, 50]},
        {"rom_upper_deg[1]": "Shoulder flexion: 150° is past the device's limit of 140°"},
    ),
    (
        {"rom_lower_deg": [-30, -20, -60, -5, -70, -20, -40]},
        {"rom_lower_deg[3]": "Elbow: -5° is past the device's limit of 0°"},
    ),
    (
        {"rom_lower_deg": [-30, -20, -60, 5, -70, -20, 55]},
        {"rom_lower_deg[6]": "Wrist flexion: the range must start below where it ends"},
    ),
    (
        {"rom_lower_deg": [-30, -20, 60, 5, -70, -20, -40]},
        {"rom_lower_deg[2]": "Shoulder rotation: the range must start below"},
    ),
    ({"rom_upper_deg": [100, 120, 60]}, {"rom_upper_deg": "highest angles) needs 7 values"}),
    ({"rom_lower_deg": []}, {"rom_lower_deg": "lowest angles) needs 7 values"}),
    ({"mas_level": 7}, {"mas_level": "0..4"}),
    ({"mas_level": -1}, {"mas_level": "0..4"}),
    ({"height_m": 0.3}, {"height_m": "outside"}),
    ({"height_m": 17.5}, {"height_m": "outside"}),
    ({"height_m": 1e308}, {"height_m": "outside"}),
    ({"mass_kg": 0}, {"mass_kg": "outside"}),
    ({"upper_arm_m": 0.5}, {"upper_arm_m": "adjustment range"}),
    ({"forearm_m": 0.1}, {"forearm_m": "adjustment range"}),
    ({"height_m": 9, "mas_level": 9}, {"height_m": "outside", "mas_level": "0..4"}),
]


@pytest.mark.parametrize(("changes", "expected"), BAD)
def test_invalid_patients_are_422_naming_the_field(client, team, changes, expected):
    r = client.post(PATIENTS, json=patient_body(**changes), headers=team.alice.headers)
    errors = _errors(r)
    assert set(errors) == set(expected)
    for field, words in expected.items():
        assert words in errors[field]
        if not field.startswith("rom_"):  # ROM messages name the joint in words instead
            assert field.split("[")[0] in errors[field]
    assert client.get(PATIENTS, headers=team.alice.headers).json()["total"] == 0


@pytest.mark.parametrize(
    ("raw", "field"),
    [
        ('"height_m": NaN', "height_m"),
        ('"height_m": Infinity', "height_m"),
        ('"mas_level": 1.5', "mas_level"),
        ('"mas_level": true', "mas_level"),
        ('"arm_side": "both"', "arm_side"),
        ('"code": "Jane Doe"', "code"),
        ('"notes": "a\\u0000b"', "notes"),
        ('"rom_lower_deg": [0, 0, 0, 0, 0, 0, NaN]', "rom_lower_deg"),
    ],
)
def test_malformed_values_are_422_naming_the_field(client, team, raw, field):
    body = patient_body()
    key = raw.split('"')[1]
    body.pop(key, None)
    text = "{" + ", ".join(f'"{k}": {v!r}'.replace("'", '"') for k, v in body.items())
    text += f", {raw}}}"
    r = client.post(
        PATIENTS,
        content=text.encode(),
        headers={**team.alice.headers, "Content-Type": "application/json"},
    )
    assert r.status_code == 422, r.text
    assert field in {e["loc"][1] for e in r.json()["detail"]}


def test_a_patch_is_validated_against_the_whole_record(client, team):
    p = _create(client, team.alice)
    url = f"{PATIENTS}/{p['id']}"
    # the stored upper limit of J4 is 110: a new lower limit of 115 alone is inside the
    # device range but above the patient's own upper limit
    lower = list(p["rom_lower_deg"])
    lower[3] = 115
    errors = _errors(client.patch(url, json={"rom_lower_deg": lower}, headers=team.alice.headers))
    assert list(errors) == ["rom_lower_deg[3]"]
    assert errors["rom_lower_deg[3]"].startswith("Elbow: the range must start below where it ends")
    r = client.patch(url, json={"height_m": None}, headers=team.alice.headers)
    assert r.status_code == 422 and "height_m cannot be null" in r.text
    assert client.get(url, headers=team.alice.headers).json() == p  # nothing changed


def test_duplicate_codes_are_409(client, team):
    """Codes are unique per therapist (issue 11: no enumeration of others' codes)."""
    _create(client, team.bob, code="P-7")
    r = client.post(PATIENTS, json=patient_body(code="P-7"), headers=team.bob.headers)
    assert r.status_code == 409 and "P-7" in r.json()["detail"]
    other = _create(client, team.bob, code="P-8")
    r = client.patch(f"{PATIENTS}/{other['id']}", json={"code": "P-7"}, headers=team.bob.headers)
    assert r.status_code == 409
    _create(client, team.alice, code="P-7")  # alice's own P-7: no conflict with bob's
    r = client.patch(f"{PATIENTS}/{other['id']}", json={"code": "P-8"}, headers=team.bob.headers)
    assert r.status_code == 200  # keeping one's own code is no conflict


def test_a_patient_with_sessions_cannot_be_deleted(client, team, app):
    p = _create(client, team.alice)
    with app.state.sessionmaker() as s:
        s.add(
            TherapySession(
                patient_id=p["id"],
                therapist_id=team.alice.id,
                mode="passive",
                exercises=[{"exercise_id": 1, "repetitions": 3, "speed": 1.0}],
                controller="rbf-ftsmc-pp",
                plant={"kind": "sim"},
                clock="fast",
            )
        )
        s.commit()
    r = client.delete(f"{PATIENTS}/{p['id']}", headers=team.alice.headers)
    assert r.status_code == 409 and "session" in r.json()["detail"]
    assert client.get(f"{PATIENTS}/{p['id']}", headers=team.alice.headers).status_code == 200


def test_creation_and_limit_edits_are_audited(client, team):
    p = _create(client, team.alice)
    url = f"{PATIENTS}/{p['id']}"
    upper = list(p["rom_upper_deg"])
    upper[3] = 90.0
    client.patch(
        url, json={"rom_upper_deg": upper, "notes": "tired today"}, headers=team.alice.headers
    )
    client.patch(url, json={"rom_upper_deg": upper}, headers=team.alice.headers)  # no change
    client.delete(url, headers=team.alice.headers)
    entries = client.get("/api/v1/audit", headers=team.admin.headers).json()["items"]
    patient_entries = [e for e in reversed(entries) if e["target"] == f"patient:{p['id']}"]
    assert [(e["action"], e["user_id"]) for e in patient_entries] == [
        ("patient.create", team.alice.id),
        ("patient.limits", team.alice.id),
        ("patient.update", team.alice.id),
        ("patient.delete", team.alice.id),
    ]
    created, limits, update, _ = (e["detail"] for e in patient_entries)
    assert created["rom_upper_deg"] == p["rom_upper_deg"] and created["code"] == "P-001"
    assert limits["rom_upper_deg"] == {"from": p["rom_upper_deg"], "to": upper}
    assert update == {"fields": ["notes"]}  # which field, never its text
    assert "tired today" not in str(entries)


def test_pagination_is_bounded(client, team):
    for i in range(3):
        _create(client, team.alice, code=f"P-{i}")
    page = client.get(f"{PATIENTS}?limit=2&offset=1", headers=team.alice.headers).json()
    assert [p["code"] for p in page["items"]] == ["P-1", "P-2"] and page["total"] == 3
    assert client.get(f"{PATIENTS}?limit=100000", headers=team.alice.headers).status_code == 422
    assert client.get(f"{PATIENTS}/0", headers=team.alice.headers).status_code == 422


def test_a_duplicate_that_slips_past_the_check_is_still_409(client, team, monkeypatch):
    """Two requests racing: the database's unique constraint answers, as a 409."""
    from app.server.routers import patients

    _create(client, team.alice, code="RACE")
    monkeypatch.setattr(patients, "_code_free", lambda *args: None)
    r = client.post(PATIENTS, json=patient_body(code="RACE"), headers=team.alice.headers)
    assert r.status_code == 409 and "conflicts with existing data" in r.json()["detail"]
    listed = client.get(PATIENTS, headers=team.admin.headers).json()
    assert listed["total"] == 1  # and nothing half-written


def test_a_422_does_not_echo_what_was_sent(client, team):
    r = client.post(PATIENTS, json=patient_body(code="Jane Doe 1950"), headers=team.alice.headers)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "code"]
    assert "Jane" not in r.text
