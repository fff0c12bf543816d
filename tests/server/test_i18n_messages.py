"""The API's own messages in the request's language (app/server/i18n.py, lang_fr.py).

- the catalogue: every ``tr()``/``N_()`` literal of app/ has a French entry with the
  same placeholders, no French entry is unused, and ``tr()`` is never given an f-string;
- ``Accept-Language``: q-values, regions, ``*``, garbage; the language reaches the
  threadpool FastAPI runs sync endpoints in;
- through the API, with ``Accept-Language: fr`` and without: a message of each kind
  (patients' ROM past the device, a 409 session transition, 404s, a 401 reason, a
  pydantic 422, an exercise's waypoints, a password, an assessment's joints); English
  stays word for word what it was;
- numbers with a decimal comma, the joints' words those of static/js/lang/fr.js.
"""

from __future__ import annotations

import ast
import asyncio
import string
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.server import i18n, lang_fr
from app.server.errors import pydantic_french
from app.server.i18n import LanguageMiddleware, parse_accept_language, tr
from app.server.validation import (
    JOINT_WORDS,
    device_limits,
    joint_word,
    limit_message,
    plain_degrees,
    speed_message,
)

from .conftest import PASSWORD, new_session, patient_body

APP = Path(__file__).resolve().parents[2] / "app"
PATIENTS = "/api/v1/patients"
FR = {"Accept-Language": "fr"}


def _msgids() -> dict[str, str]:
    """Every literal given to ``tr``/``N_`` in app/ → where (file:line)."""
    found: dict[str, str] = {}
    for path in sorted(APP.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in ("tr", "N_")
                and node.args
            ):
                arg = node.args[0]
                where = f"{path.relative_to(APP.parent)}:{node.lineno}"
                assert not isinstance(arg, ast.JoinedStr), f"an f-string given to tr: {where}"
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    found.setdefault(arg.value, where)
    return found


def _fields(template: str) -> set[str]:
    return {name for _, name, _, _ in string.Formatter().parse(template) if name is not None}


def test_every_message_has_a_french_entry_with_the_same_placeholders() -> None:
    msgids = _msgids()
    assert len(msgids) > 100  # the scan finds the messages (not an empty walk)
    missing = {m: w for m, w in msgids.items() if m not in lang_fr.MESSAGES}
    assert not missing, missing
    differ = {
        m: (sorted(_fields(m)), sorted(_fields(f)))
        for m, f in lang_fr.MESSAGES.items()
        if _fields(m) != _fields(f)
    }
    assert not differ, differ


def test_no_french_entry_is_unused() -> None:
    unused = sorted(set(lang_fr.MESSAGES) - set(_msgids()))
    assert not unused, unused


def test_french_puts_a_space_before_a_colon() -> None:
    """French typography: « Coude : … » (not inside quoted JSON such as "clock": …)."""
    tight = [
        f
        for f in lang_fr.MESSAGES.values()
        if any(f[i] == ":" and f[i - 1] not in ' "' for i in range(1, len(f)))
    ]
    assert not tight, tight


@pytest.mark.parametrize(
    ("header", "language"),
    [
        (None, "en"),
        ("", "en"),
        ("fr", "fr"),
        ("FR", "fr"),
        ("fr-CA", "fr"),
        ("fr-CA,fr;q=0.9,en;q=0.8", "fr"),
        ("en-US,en;q=0.9,fr;q=0.8", "en"),
        ("de-DE,fr;q=0.5,en;q=0.3", "fr"),  # the first known, by q
        ("en;q=0.2, fr;q=0.7", "fr"),  # q decides, not the order
        ("fr;q=0.5, en;q=0.5", "fr"),  # a tie: the earlier
        ("fr;q=0, en", "en"),  # q=0: not acceptable
        ("fr;q=0", "en"),
        ("de, it", "en"),  # none known
        ("*", "en"),
        ("de, *;q=0.5, fr;q=0.4", "en"),
        ("fr;q=abc, en;q=0.1", "en"),  # an unreadable q refuses its range
        ("fr;q=nan", "en"),
        ("fr;q=2", "en"),
        ("français", "en"),
        ("fr_CA", "en"),  # not a language tag
        (";;;,,,", "en"),
        ("x" * 10_000, "en"),
        (",".join(["de"] * 100 + ["fr"]), "en"),  # only the first 32 ranges are read
    ],
)
def test_accept_language_is_parsed(header: str | None, language: str) -> None:
    assert parse_accept_language(header) == language


def _probe_app() -> FastAPI:
    probe = FastAPI()
    probe.add_middleware(LanguageMiddleware)

    @probe.get("/sync")
    def in_thread() -> dict[str, str]:  # FastAPI runs it in its threadpool
        return {"language": i18n.current(), "msg": tr("session {id} not found", id=3)}

    @probe.get("/async")
    async def in_loop() -> dict[str, str]:
        await asyncio.sleep(0)
        return {"language": i18n.current()}

    return probe


def test_the_language_reaches_sync_endpoints_in_the_threadpool() -> None:
    with TestClient(_probe_app()) as c:
        fr = c.get("/sync", headers={"Accept-Language": "fr-CA,en;q=0.5"}).json()
        assert fr == {"language": "fr", "msg": "séance 3 introuvable"}
        assert c.get("/sync").json() == {"language": "en", "msg": "session 3 not found"}
        assert c.get("/async", headers=FR).json() == {"language": "fr"}
        assert c.get("/async").json() == {"language": "en"}  # reset after each request
    assert i18n.current() == "en"


def test_numbers_and_joints_follow_the_language() -> None:
    token = i18n.use("fr")
    try:
        assert plain_degrees(150.5) == "150,5°"
        assert plain_degrees(-0.04) == "0°"
        assert joint_word(4) == "Coude"
        assert joint_word(9) == "J9"
        assert limit_message(4, "upper position", 2.2, 2.0944, 2.0, "patient's") == (
            "Coude : l'exercice atteint 126,1°, au-delà de la limite du patient (120°) (à 2,00 s)"
        )
        assert speed_message(4, 1.0, 0.5, 1.0, 1.25).startswith(
            "Coude : l'exercice irait jusqu'à 57,3 °/s (dès 1,25 s) ; au plus 28,6 °/s est "
            "permis (50 % de la limite de sécurité de 57 °/s"
        )
    finally:
        i18n._language.reset(token)
    assert plain_degrees(150.5) == "150.5°"
    assert joint_word(4) == "Elbow"
    assert limit_message(4, "upper position", 2.2, 2.0944, 2.0, "patient's") == (
        "Elbow: the exercise reaches 126.1°, past the patient's limit of 120° (at 2.00 s)"
    )


def test_the_french_joint_words_are_the_dashboards() -> None:
    from tests.ui.test_i18n import catalogue

    fr = catalogue("fr")
    assert len(lang_fr.JOINT_WORDS) == len(JOINT_WORDS)
    assert [fr[f"joint.word.{j}"] for j in range(len(JOINT_WORDS))] == list(lang_fr.JOINT_WORDS)


def test_pydantic_errors_in_french_from_their_type_and_context() -> None:
    assert pydantic_french({"type": "missing", "msg": "Field required"}) == "est obligatoire"
    le = {"type": "less_than_equal", "msg": "Input should be …", "ctx": {"le": 1.5}}
    assert pydantic_french(le) == "doit être inférieur ou égal à 1,5"
    lit = {"type": "literal_error", "ctx": {"expected": "'right' or 'left'"}}
    assert pydantic_french(lit) == "doit être 'right' ou 'left'"
    value = {"type": "value_error", "msg": "Value error, x", "ctx": {"error": ValueError("y")}}
    assert pydantic_french(value) == "y"
    other = {"type": "url_scheme", "msg": "URL scheme should be 'http'", "ctx": {}}
    assert pydantic_french(other) == "URL scheme should be 'http'"  # not worded: English


# ---- through the API: French when asked, English as before otherwise ----


def _rom_past_the_device(client, team, headers: dict[str, str]) -> dict:
    upper = list(device_limits().upper_deg)
    upper[3] = 150.5  # the elbow
    r = client.post(
        PATIENTS, json=patient_body(rom_upper_deg=upper), headers={**team.alice.headers, **headers}
    )
    assert r.status_code == 422, r.text
    [err] = r.json()["detail"]
    return err


def test_a_rom_past_the_device_in_french(client, team) -> None:
    err = _rom_past_the_device(client, team, FR)
    assert err["msg"] == "Coude : 150,5° dépasse la limite de l'appareil (120°)"
    assert err["loc"] == ["body", "rom_upper_deg", 3]  # for scripts: unchanged
    assert err["ctx"] == {"joint": 4, "value_deg": 150.5, "limit_deg": 120.0}
    en = _rom_past_the_device(client, team, {})
    assert en["msg"] == "Elbow: 150.5° is past the device's limit of 120°"
    assert _rom_past_the_device(client, team, {"Accept-Language": "de"})["msg"] == en["msg"]


def test_a_session_transition_refused_in_french(client, team) -> None:
    sid = new_session(client, team.alice)
    url = f"/api/v1/sessions/{sid}/pause"
    r = client.post(url, headers={**team.alice.headers, "Accept-Language": "fr-FR"})
    assert r.status_code == 409, r.text
    assert r.json()["detail"] == (
        "impossible de mettre en pause une séance prévue ; c'est possible quand elle est en cours"
    )
    r = client.post(url, headers=team.alice.headers)
    assert r.json()["detail"] == (
        "cannot pause a session that is idle; pause is allowed when running"
    )


def test_not_found_in_french(client, team) -> None:
    fr = {**team.alice.headers, **FR}
    assert client.get("/api/v1/sessions/999", headers=fr).json()["detail"] == (
        "séance 999 introuvable"
    )
    assert client.get(f"{PATIENTS}/999", headers=fr).json()["detail"] == "patient 999 introuvable"
    r = client.get("/api/v1/exercises/no-such", headers=fr)
    assert r.status_code == 404
    assert r.json()["detail"] == "exercice 'no-such' introuvable"
    r = client.get(f"{PATIENTS}/999", headers=team.alice.headers)
    assert r.json()["detail"] == "patient 999 not found"


def test_a_401_reason_in_french_starts_with_deconnecte(client, team, app) -> None:
    from app.server.models import User

    with app.state.sessionmaker() as session:
        user = session.get(User, team.alice.id)
        assert user is not None
        user.token_version += 1  # as a sign-out does
        session.commit()
    r = client.get(PATIENTS, headers={**team.alice.headers, **FR})
    assert r.status_code == 401
    # static/js/app.js shows a 401's reason when it starts with "Déconnecté"
    assert r.json()["detail"] == (
        "déconnecté (une déconnexion, un changement de mot de passe ou de rôle) : reconnectez-vous"
    )
    r = client.get(PATIENTS, headers=team.alice.headers)
    assert r.json()["detail"] == "signed out (a sign-out, a password or role change): sign in again"
    bad = {"Authorization": "Bearer nonsense", **FR}
    assert client.get(PATIENTS, headers=bad).json()["detail"] == "jeton invalide"
    none = client.get(PATIENTS, headers=FR)  # no token: FastAPI's own 401, in French
    assert (none.status_code, none.json()["detail"]) == (401, "non authentifié")
    assert none.headers["WWW-Authenticate"] == "Bearer"
    assert client.get(PATIENTS).json()["detail"] == "Not authenticated"
    assert client.get("/api/v1/no-such", headers=FR).json()["detail"] == "introuvable"
    assert client.get("/api/v1/no-such").json()["detail"] == "Not Found"


def test_a_wrong_password_in_french(client, team) -> None:
    body = {"username": "alice", "password": "not her password"}
    r = client.post("/api/v1/auth/token", data=body, headers=FR)
    assert r.status_code == 401
    assert r.json()["detail"] == "nom d'utilisateur ou mot de passe incorrect"


def test_pydantic_422_in_french_and_english_unchanged(client, team) -> None:
    body = patient_body(arm_side="middle")
    del body["code"]
    fr = client.post(PATIENTS, json=body, headers={**team.alice.headers, **FR})
    assert fr.status_code == 422, fr.text
    by_field = {tuple(e["loc"]): (e["type"], e["msg"]) for e in fr.json()["detail"]}
    assert by_field[("body", "code")] == ("missing", "est obligatoire")
    assert by_field[("body", "arm_side")] == ("literal_error", "doit être 'right' ou 'left'")
    en = client.post(PATIENTS, json=body, headers=team.alice.headers)
    by_field = {tuple(e["loc"]): e["msg"] for e in en.json()["detail"]}
    assert by_field[("body", "code")] == "Field required"
    assert by_field[("body", "arm_side")] == "Input should be 'right' or 'left'"


def test_a_bounded_number_in_french(client, team) -> None:
    sid = new_session(client, team.alice)
    url = f"/api/v1/sessions/{sid}/assistance"
    r = client.post(url, json={"level": 1.5}, headers={**team.alice.headers, **FR})
    assert r.status_code == 422, r.text
    [err] = r.json()["detail"]
    assert (err["type"], err["msg"]) == ("less_than_equal", "doit être inférieur ou égal à 1")


def test_an_exercise_waypoint_past_the_device_in_french(client, team) -> None:
    q = [0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0]
    far = [0.0, 0.0, 0.0, 130.5, 0.0, 0.0, 0.0]
    body = {
        "name": "Too far",
        "units": "deg",
        "waypoints": [{"t": 0, "q": q}, {"t": 2.5, "q": far}, {"t": 5, "q": q}],
    }
    r = client.post("/api/v1/exercises", json=body, headers={**team.alice.headers, **FR})
    assert r.status_code == 422, r.text
    assert [e["msg"] for e in r.json()["detail"]] == [
        "waypoints[1] (t = 2,5 s) : Coude : 130,5° dépasse la limite de l'appareil (120°)"
    ]
    r = client.post("/api/v1/exercises", json=body, headers=team.alice.headers)
    assert [e["msg"] for e in r.json()["detail"]] == [
        "waypoints[1] (t = 2.5 s): Elbow: 130.5° is past the device's limit of 120°"
    ]


def test_an_assessments_joints_in_french(client, team) -> None:
    r = client.post(PATIENTS, json=patient_body(), headers=team.alice.headers)
    pid = r.json()["id"]
    url = f"{PATIENTS}/{pid}/assessments"
    r = client.post(
        url, json={"kind": "rom-active", "joints": [4, 4]}, headers={**team.alice.headers, **FR}
    )
    assert r.status_code == 422, r.text
    msgs = [e["msg"] for e in r.json()["detail"]]
    assert msgs == ["Coude (J4) est nommée deux fois : nommez chaque articulation une fois"]


def test_a_weak_password_in_french(client, team) -> None:
    body = {"current_password": PASSWORD, "new_password": "passwordpassword"}
    url = "/api/v1/users/me/password"
    r = client.post(url, json=body, headers={**team.alice.headers, **FR})
    assert r.status_code == 422, r.text
    [err] = r.json()["detail"]
    assert err["loc"] == ["body", "new_password"]
    # zxcvbn's own warning is English: the French names the general reason
    assert err["msg"].startswith(
        "le mot de passe est trop facile à deviner (il suit un modèle courant) : choisissez"
    )
    [err] = client.post(url, json=body, headers=team.alice.headers).json()["detail"]
    assert err["msg"].startswith("password is too easy to guess (")


@pytest.mark.parametrize(
    ("phase", "french"),
    [
        (
            {"joint": 3, "direction": 1, "action": "passive"},
            "Relâchez le coude : le robot l'amène lentement vers le haut (+)",
        ),
        (
            {"joint": 6, "direction": 0, "action": "position"},
            "Relâchez le poignet : le robot l'amène à la position de test (Flexion du poignet)",
        ),
        (
            {"joint": 1, "direction": -1, "action": "return"},
            "Relâchez l'épaule : le robot l'amène au point de départ (Flexion de l'épaule)",
        ),
        (
            {"joint": 3, "direction": -1, "action": "push"},
            "Coude : poussez vers le bas aussi fort que possible",
        ),
        ({"joint": 3, "direction": 1}, "Coude : bougez aussi loin que possible, vers le haut (+)"),
        ({"joint": 3, "direction": 0, "action": "rest"}, "Coude : repos"),
    ],
)
def test_an_assessments_instructions_in_french(phase: dict, french: str) -> None:
    from app.server.routers.assessments import _instruction

    token = i18n.use("fr")
    try:
        assert _instruction(phase) == french
    finally:
        i18n._language.reset(token)


def test_the_runtimes_refusals_are_worded_from_their_facts() -> None:
    """The control runtime refuses in English words and facts; the API answers in the
    request's language from the facts (the words only when there are none)."""
    from app.runtime.manager import IllegalTransition, LeaseConflict, RuntimeUnavailable
    from app.server.i18n import N_
    from app.server.routers.sessions import refusal

    illegal = IllegalTransition(
        "cannot pause a session that is stopped; pause is allowed when running",
        {"action": "pause", "state": "stopped", "allowed": ["running"]},
    )
    held = LeaseConflict("words", {"target": "udp:10.0.0.5:9000", "holder": 7, "state": "paused"})
    could_not = N_("the control runtime could not start it: {why}")
    token = i18n.use("fr")
    try:
        r = refusal(illegal, could_not)
        assert r.status_code == 409
        assert r.detail.startswith("impossible de mettre en pause une séance arrêtée ;")
        r = refusal(held, could_not)
        assert r.status_code == 409 and r.detail == (
            "le robot à udp:10.0.0.5:9000 est utilisé par la séance 7 (en pause) ; "
            "arrêtez d'abord cette séance"
        )
        r = refusal(RuntimeUnavailable("it broke"), could_not)
        assert r.status_code == 503 and r.detail.endswith(" : it broke")
        assert refusal(IllegalTransition("bare words"), could_not).detail == "bare words"
    finally:
        i18n._language.reset(token)
    assert refusal(illegal, could_not).detail == str(illegal)  # English: the same words
    assert refusal(held, could_not).detail == (
        "the robot at udp:10.0.0.5:9000 is in use by session 7 (paused); stop that session first"
    )


def test_the_built_in_library_reads_french(client, team):
    from app.server import lang_fr
    from control.trajectories import EXERCISES

    # every built-in has its French name and description
    assert set(lang_fr.WORDS["exercise"]) == set(EXERCISES)
    assert set(lang_fr.WORDS["exercise-description"]) == set(EXERCISES)
    fr = {**team.alice.headers, "Accept-Language": "fr"}
    got = client.get("/api/v1/exercises/elbow-flexion", headers=fr).json()
    assert got["name"] == "Flexion/extension du coude"
    assert got["description"].startswith("J4 10° ↔ 100°, bras le long du tronc")
    listed = client.get("/api/v1/exercises", headers=fr).json()["items"]
    assert {x["id"]: x["name"] for x in listed}["drinking"] == "Tâche de boire"
    en = client.get("/api/v1/exercises/elbow-flexion", headers=team.alice.headers).json()
    assert en["name"] == "Elbow flexion/extension"
