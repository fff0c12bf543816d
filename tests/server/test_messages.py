"""Messages name the joint in words and degrees ("Elbow: 150° is past the device's limit
of 120°"), through the API, and keep the machine-readable detail (the field's path, the
joint) for scripts; the pages' clinical names are the server's."""

from __future__ import annotations

import re

from app.server.validation import JOINT_WORDS, apart, device_limits, limit_message

from .conftest import patient_body

PATIENTS = "/api/v1/patients"
DEVICE_UPPER = list(device_limits().upper_deg)  # the device's own, in degrees


def _detail(r) -> list[dict]:
    assert r.status_code == 422, r.text
    return r.json()["detail"]


def test_a_rom_past_the_device_limit_names_the_joint_in_words_and_degrees(client, team):
    upper = list(DEVICE_UPPER)
    upper[3] = 150.0  # the elbow
    r = client.post(PATIENTS, json=patient_body(rom_upper_deg=upper), headers=team.alice.headers)
    [err] = _detail(r)
    assert err["msg"] == "Elbow: 150° is past the device's limit of 120°"
    assert err["loc"] == ["body", "rom_upper_deg", 3]
    assert err["ctx"] == {"joint": 4, "value_deg": 150.0, "limit_deg": 120.0}


def test_a_range_that_ends_before_it_starts_says_so_in_words(client, team):
    lower = [-30.0, -20.0, -60.0, 0.0, -70.0, -20.0, -40.0]
    upper = list(DEVICE_UPPER)
    lower[0], upper[0] = 50.0, 40.0  # J1 from 50° to 40°
    body = patient_body(rom_lower_deg=lower, rom_upper_deg=upper)
    [err] = _detail(client.post(PATIENTS, json=body, headers=team.alice.headers))
    assert err["msg"] == (
        "Shoulder abduction: the range must start below where it ends (50° is not below 40°)"
    )
    assert err["loc"] == ["body", "rom_lower_deg", 0] and err["ctx"]["joint"] == 1


def test_an_exercise_outside_a_patients_range_is_said_in_degrees(client, team):
    upper = list(DEVICE_UPPER)
    upper[3] = 60.0  # elbow 0..60°: elbow flexion goes to ~100°
    r = client.post(PATIENTS, json=patient_body(rom_upper_deg=upper), headers=team.alice.headers)
    pid = r.json()["id"]
    v = client.post(
        f"/api/v1/exercises/elbow-flexion/validate?patient_id={pid}", headers=team.alice.headers
    ).json()
    [x] = v["violations"]
    assert (x["joint"], x["limit"]) == (4, "upper position")  # the detail for scripts
    said = re.fullmatch(
        r"Elbow: the exercise reaches ([0-9.]+)°, past the patient's limit of 60° "
        r"\(at [0-9.]+ s\)",
        x["message"],
    )
    assert said is not None, x["message"]
    assert float(said[1]) > 60.0
    assert "rad" not in x["message"]


def test_close_values_are_never_written_the_same():
    # 1.66 rad vs 1.66 rad, as the issue saw it: enough decimals to tell them apart
    a, b = apart(95.1234, 95.12, "°")
    assert a != b and (a, b) == ("95.123°", "95.12°")
    assert apart(150.0, 120.0, "°") == ("150°", "120°")
    text = limit_message(2, "torque", 40.0031, 40.0, 2.79, "patient's")
    assert text == (
        "Shoulder flexion: the exercise needs up to 40.003 N·m, over the patient's torque "
        "limit of 40 N·m (at 2.79 s)"
    )


def test_the_pages_name_the_joints_as_the_servers_messages_do():
    """The pages' joint words (static/js/lang/en.js ``joint.word.*``, which words.js
    JOINT_WORDS reads) are the server's (validation.JOINT_WORDS)."""
    from tests.ui.test_i18n import catalogue

    en = catalogue("en")
    assert [en[f"joint.word.{j}"] for j in range(len(JOINT_WORDS))] == list(JOINT_WORDS)
