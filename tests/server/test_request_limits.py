"""What a request may set (issue 11), through the public API.

- **Gains**: every gain has a finite range; out of it is a 422 naming the gain, the
  joint, the value and the range; a non-finite number never reaches the database, and
  what is stored reads back as strict JSON.
- **Hardware targets**: IP literals or resolvable names inside the allowed networks;
  link-local (metadata), broadcast, multicast, unspecified and junk refused; checked
  again at start, and the control process gets the checked address. No real DNS: the
  resolver is a dependency these tests override.
- **No enumeration**: patient codes are unique per therapist.
- **Strict types**: booleans are not numbers, strings are not integers, only ASCII
  digits, in JSON, query strings and CSV alike.

The app here has no control runtime (``runtime=None``): nothing in these checks needs
one, and the start test gives the route a recording stand-in.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import func, select, text

from app.runtime import targets
from app.runtime.manager import RuntimeUnavailable
from app.server.app import create_app
from app.server.models import Patient, TherapySession
from app.server.routers import sessions as sessions_router
from app.server.settings import Settings

from .conftest import Team, patient_body

PATIENTS = "/api/v1/patients"
SESSIONS = "/api/v1/sessions"
EXERCISES = "/api/v1/exercises"
ELBOW = [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}]
NAMES = {
    "robot.lan": ["192.168.1.20"],
    "two-faced.lan": ["192.168.1.21", "169.254.169.254"],
    "v6.lan": ["fd00::20"],
}


class FakeDNS:
    """A resolver from a table; a name not in it does not resolve (like NXDOMAIN)."""

    def __init__(self, names: dict[str, list[str]]) -> None:
        self.names = dict(names)
        self.asked: list[tuple[str, float]] = []

    def __call__(self, name: str, timeout: float) -> Sequence[str]:
        self.asked.append((name, timeout))
        if name not in self.names:
            raise OSError(f"no such name {name!r}")
        return self.names[name]


@pytest.fixture
def app(settings: Settings) -> FastAPI:
    return create_app(settings, runtime=None)


@pytest.fixture
def dns(app: FastAPI) -> FakeDNS:
    fake = FakeDNS(NAMES)
    app.dependency_overrides[sessions_router.get_resolver] = lambda: fake
    return fake


def _patient(client: TestClient, actor: Any, code: str = "P-001", **kw: Any) -> int:
    r = client.post(PATIENTS, json=patient_body(code, **kw), headers=actor.headers)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _session_body(pid: int, **kw: Any) -> dict[str, Any]:
    return {"patient_id": pid, "exercises": ELBOW, "clock": "fast", **kw}


def _strict_json(raw: str) -> Any:
    def refuse(constant: str) -> Any:
        raise ValueError(f"{constant} is not JSON")

    return json.loads(raw, parse_constant=refuse)


def _count(app: FastAPI, model: Any) -> int:
    with app.state.sessionmaker() as db:
        return int(db.scalar(select(func.count()).select_from(model)) or 0)


def _detail(r: Any) -> str:
    return json.dumps(r.json()["detail"], ensure_ascii=False)


# -- gains --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("controller", "gains", "words"),
    [
        ("rbf-ftsmc-pp", {"k": 1e300}, ["FtsmcGains.k", "J1 = 1e+300", "(0, 2000]", "eq 10"]),
        (
            "pd-gravity",
            {"kp": 1e9, "kd": 0},
            ["PdGravityGains.kp", "J1 = 1e+09", "[0, 100000]", "N·m/rad"],
        ),
        ("rbf-ftsmc-pp", {"beta4": 50}, ["beta4", "J1 = 50", "[0, 10]"]),
        ("fxtsmc", {"k3": [10, 10, 10, 10, 10, 10, 5000]}, ["k3", "J7 = 5000", "[0, 2000]"]),
        ("computed-torque", {"kd": 2e3}, ["kd", "[0, 1000]"]),
        ("rbf-ftsmc-pp", {"w_max": 1e7}, ["w_max", "(0, 100000] or inf (off)"]),
        ("rbf-ftsmc-pp", {"k": True}, ["FtsmcGains.k", "not a number"]),
        ("rbf-ftsmc-pp", {"rate_normalise": 1}, ["rate_normalise", "one of True, False"]),
    ],
)
def test_a_gain_out_of_its_range_is_a_422_naming_it(
    client: TestClient, team: Team, app: FastAPI, controller: str, gains: dict, words: list
) -> None:
    pid = _patient(client, team.alice)
    body = _session_body(pid, controller=controller, gains=gains)
    r = client.post(SESSIONS, json=body, headers=team.alice.headers)
    assert r.status_code == 422, r.text
    for w in words:
        assert w in _detail(r), (w, r.text)
    assert _count(app, TherapySession) == 0


@pytest.mark.parametrize(
    "raw",
    [
        '{"k": Infinity}',
        '{"k": -Infinity}',
        '{"k": NaN}',
        '{"k": 1e999}',  # Python's reader makes it inf
        '{"k": [100, 100, 100, NaN, 500, 400, 600]}',
    ],
)
def test_a_non_finite_gain_is_refused_at_the_edge(
    client: TestClient, team: Team, app: FastAPI, raw: str
) -> None:
    pid = _patient(client, team.alice)
    content = (
        f'{{"patient_id": {pid}, "exercises": {json.dumps(ELBOW)}, "clock": "fast", '
        f'"gains": {raw}}}'
    )
    headers = {**team.alice.headers, "content-type": "application/json"}
    r = client.post(SESSIONS, content=content, headers=headers)
    assert r.status_code == 422, r.text
    assert "finite" in r.text
    assert _count(app, TherapySession) == 0


def test_non_finite_numbers_are_refused_in_every_body(
    client: TestClient, team: Team, app: FastAPI
) -> None:
    headers = {**team.alice.headers, "content-type": "application/json"}
    body = json.dumps(patient_body("P-INF")).replace("1.72", "Infinity")
    assert client.post(PATIENTS, content=body, headers=headers).status_code == 422
    pid = _patient(client, team.alice)
    for value in ("NaN", "Infinity", "-Infinity"):
        content = (
            f'{{"patient_id": {pid}, "exercises": {json.dumps(ELBOW)}, "assistance": {value}}}'
        )
        assert client.post(SESSIONS, content=content, headers=headers).status_code == 422
    plan = '[{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": NaN}]'
    content = f'{{"patient_id": {pid}, "exercises": {plan}}}'
    assert client.post(SESSIONS, content=content, headers=headers).status_code == 422
    waypoints = '[{"t": 0, "q": [0,0,0,1.5,0,0,0]}, {"t": Infinity, "q": [0,0,0,1.5,0,0,0]}]'
    content = f'{{"name": "x", "waypoints": {waypoints}}}'
    assert client.post(EXERCISES, content=content, headers=headers).status_code == 422
    assert _count(app, TherapySession) == 0


def test_what_is_stored_reads_back_as_strict_json(
    client: TestClient, team: Team, app: FastAPI
) -> None:
    pid = _patient(client, team.alice)
    gains = {"k": [100, 100, 100, 150, 500, 400, 600], "beta3": 2.5, "adaptation": "lyapunov"}
    body = _session_body(pid, gains={**gains, "rate_normalise": False, "w_max": 2000.0})
    r = client.post(SESSIONS, json=body, headers=team.alice.headers)
    assert r.status_code == 201, r.text
    with app.state.sessionmaker() as db:
        row = db.execute(
            text(
                "SELECT CAST(gains AS TEXT), CAST(plant AS TEXT), CAST(exercises AS TEXT) "
                "FROM sessions"
            )
        ).one()
        audit = db.execute(
            text("SELECT CAST(detail AS TEXT) FROM audit WHERE action = 'session.create'")
        ).scalar_one()
    stored = _strict_json(row[0])
    assert stored == {**gains, "rate_normalise": False, "w_max": 2000.0}
    assert _strict_json(row[1]) == {"kind": "sim"}
    assert _strict_json(row[2])[0]["repetitions"] == 1
    assert _strict_json(audit)["gains"] == stored


def test_the_strict_reader_bites() -> None:
    """The check above can fail: what main wrote before (``Infinity``) is refused."""
    with pytest.raises(ValueError, match="Infinity is not JSON"):
        _strict_json(json.dumps({"k": float("inf")}))


# -- hardware targets ---------------------------------------------------------------


def _hardware(host: str, port: Any = 9000) -> dict[str, Any]:
    return {"kind": "hardware", "host": host, "port": port}


@pytest.mark.parametrize(
    ("host", "words"),
    [
        ("169.254.169.254", "link-local"),
        ("::ffff:169.254.169.254", "link-local"),
        ("fe80::1", "link-local"),
        ("255.255.255.255", "broadcast"),
        ("192.168.255.255", "broadcast address of 192.168.0.0/16"),
        ("224.0.0.1", "multicast"),
        ("0.0.0.0", "unspecified"),
        ("::", "unspecified"),
        ("8.8.8.8", "outside the allowed hardware networks"),
        ("2001:db8::1", "outside the allowed hardware networks"),
        ("127.0.0.1; rm -rf /", "not an IP address or a host name"),
        ("robot.lan/../x", "not an IP address or a host name"),
        ("user@robot.lan", "not an IP address or a host name"),
        ("robot lan", "not an IP address or a host name"),
        ("röbot.lan", "not an IP address or a host name"),
        ("-robot.lan", "not an IP address or a host name"),
        ("a" * 64 + ".lan", "not an IP address or a host name"),
        ("two-faced.lan", "169.254.169.254 is link-local"),
        ("missing.lan", "cannot be resolved"),
    ],
)
def test_a_hardware_target_outside_the_rules_is_a_422(
    client: TestClient, team: Team, app: FastAPI, dns: FakeDNS, host: str, words: str
) -> None:
    pid = _patient(client, team.alice)
    body = _session_body(pid, plant=_hardware(host), clock="realtime")
    r = client.post(SESSIONS, json=body, headers=team.alice.headers)
    assert r.status_code == 422, r.text
    assert words in _detail(r), r.text
    assert _count(app, TherapySession) == 0


@pytest.mark.parametrize("port", [0, 65536, -1, "9000", True, 9000.0])
def test_a_hardware_port_is_an_integer_from_1_to_65535(
    client: TestClient, team: Team, dns: FakeDNS, port: Any
) -> None:
    pid = _patient(client, team.alice)
    body = _session_body(pid, plant=_hardware("127.0.0.1", port), clock="realtime")
    assert client.post(SESSIONS, json=body, headers=team.alice.headers).status_code == 422


@pytest.mark.parametrize(
    "host", ["127.0.0.1", "::1", "[::1]", "10.1.2.3", "172.31.0.9", "fd00::20", "robot.lan"]
)
def test_a_hardware_target_inside_the_allowed_networks_is_accepted(
    client: TestClient, team: Team, dns: FakeDNS, host: str
) -> None:
    pid = _patient(client, team.alice)
    body = _session_body(pid, plant=_hardware(host, 65535), clock="realtime")
    r = client.post(SESSIONS, json=body, headers=team.alice.headers)
    assert r.status_code == 201, r.text
    assert r.json()["plant"]["host"] == host  # stored as given; checked again at start
    if host == "robot.lan":
        assert dns.asked == [("robot.lan", targets.RESOLVE_TIMEOUT_S)]


def test_the_allowed_networks_are_a_setting(tmp_path: Any, database_url: str) -> None:
    settings = Settings(
        data_dir=tmp_path / "data",
        database_url=database_url,
        hardware_networks="203.0.113.0/24",  # type: ignore[arg-type]
    )
    app = create_app(settings, runtime=None)
    with TestClient(app) as client:
        from .conftest import add_user, token_headers

        uid = add_user(app, "carol", "therapist")
        headers = token_headers(app, uid)
        r = client.post(PATIENTS, json=patient_body(), headers=headers)
        pid = r.json()["id"]

        def create(host: str) -> int:
            body = _session_body(pid, plant=_hardware(host), clock="realtime")
            return client.post(SESSIONS, json=body, headers=headers).status_code

        assert create("203.0.113.7") == 201
        assert create("127.0.0.1") == 422  # loopback is not in this list
        assert create("203.0.113.255") == 422  # that network's broadcast, still refused
    with pytest.raises(ValueError, match="EXOREHAB_HARDWARE_NETWORKS"):
        Settings(data_dir=tmp_path / "d2", hardware_networks="10.0.0.1/8")  # type: ignore[arg-type]
    # widening to everything still keeps the metadata service out
    everything = targets.parse_networks(["0.0.0.0/0", "::/0"])
    with pytest.raises(targets.TargetRefused, match="link-local"):
        targets.check_target("169.254.169.254", 80, everything, FakeDNS({}))


class RecordingRuntime:
    """Enough of ``RuntimeManager`` for ``POST /sessions/{id}/start`` up to the launch."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.rt_cpu = None
        self.launched: list[Any] = []

    def live(self, _sid: int) -> None:
        return None

    def get(self, _sid: int) -> None:
        return None

    def estop_url(self, sid: int) -> str:
        return f"http://127.0.0.1:1/estop/{sid}"

    def launch(self, spec: Any, *_a: Any, **_kw: Any) -> dict[str, Any]:
        self.launched.append(spec)
        raise RuntimeUnavailable("a recording stand-in")


def test_the_target_is_checked_again_at_start_and_the_checked_address_is_used(
    client: TestClient, team: Team, app: FastAPI, dns: FakeDNS
) -> None:
    rt = RecordingRuntime(app.state.settings)
    app.dependency_overrides[sessions_router._runtime] = lambda: rt
    pid = _patient(client, team.alice)
    body = _session_body(pid, plant=_hardware("robot.lan"), clock="realtime")
    sid = client.post(SESSIONS, json=body, headers=team.alice.headers).json()["id"]

    r = client.post(f"{SESSIONS}/{sid}/start", headers=team.alice.headers)
    assert r.status_code == 503, r.text  # the stand-in's answer: the checks passed
    assert [s.plant["host"] for s in rt.launched] == ["192.168.1.20"]

    dns.names["robot.lan"] = ["169.254.169.254"]  # the name moved meanwhile
    r = client.post(f"{SESSIONS}/{sid}/start", headers=team.alice.headers)
    assert r.status_code == 422, r.text
    assert "169.254.169.254 is link-local" in r.text
    assert len(rt.launched) == 1  # nothing launched

    del dns.names["robot.lan"]
    r = client.post(f"{SESSIONS}/{sid}/start", headers=team.alice.headers)
    assert r.status_code == 422 and "cannot be resolved" in r.text
    assert len(rt.launched) == 1


def test_the_system_resolver_waits_a_bounded_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """A lookup that hangs is a refusal after ``timeout``, not a hung request."""
    release = threading.Event()

    def hanging(*_a: Any, **_kw: Any) -> list[Any]:
        release.wait(60)
        raise OSError("released")

    monkeypatch.setattr(targets.socket, "getaddrinfo", hanging)
    try:
        with pytest.raises(TimeoutError, match=r"within 0\.05 s"):
            targets.system_resolver("slow.lan", 0.05)
        nets = targets.parse_networks(targets.DEFAULT_NETWORKS)
        with pytest.raises(targets.TargetRefused, match=r"no answer within 0\.05 s"):
            targets.check_target("slow.lan", 1, nets, targets.system_resolver, timeout=0.05)
    finally:
        release.set()


# -- no enumeration -----------------------------------------------------------------


def test_patient_codes_are_unique_per_therapist(
    client: TestClient, team: Team, app: FastAPI
) -> None:
    alice_pb = _patient(client, team.alice, "PB-001")
    bob_pb = _patient(client, team.bob, "PB-001")  # another clinic's PB-001: fine
    assert alice_pb != bob_pb

    r = client.post(PATIENTS, json=patient_body("PB-001"), headers=team.alice.headers)
    assert r.status_code == 409
    assert r.json()["detail"] == "you already have a patient with code 'PB-001'"

    other = _patient(client, team.bob, "PB-002")
    r = client.patch(f"{PATIENTS}/{other}", json={"code": "PB-001"}, headers=team.bob.headers)
    assert r.status_code == 409 and "you already have" in r.text

    # an admin moving bob's PB-001 to alice, who has one: refused, nothing changed
    r = client.patch(
        f"{PATIENTS}/{bob_pb}", json={"therapist_id": team.alice.id}, headers=team.admin.headers
    )
    assert r.status_code == 409
    assert r.json()["detail"] == f"user {team.alice.id} already has a patient with code 'PB-001'"
    with app.state.sessionmaker() as db:
        assert db.get(Patient, bob_pb).therapist_id == team.bob.id
        actions = db.execute(text("SELECT action FROM audit")).scalars().all()
    assert "patient.reassign" not in actions

    r = client.patch(
        f"{PATIENTS}/{other}", json={"therapist_id": team.alice.id}, headers=team.admin.headers
    )
    assert r.status_code == 200 and r.json()["therapist_id"] == team.alice.id


def test_the_database_holds_the_per_therapist_rule(team: Team, app: FastAPI) -> None:
    """Two concurrent creates cannot both pass: the constraint is (therapist, code)."""
    from sqlalchemy.exc import IntegrityError

    values = patient_body("PB-009")
    with app.state.sessionmaker() as db:
        db.add(Patient(**values, therapist_id=team.alice.id))
        db.add(Patient(**values, therapist_id=team.bob.id))
        db.commit()
        db.add(Patient(**values, therapist_id=team.alice.id))
        with pytest.raises(IntegrityError):
            db.commit()


# -- strict types -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"height_m": True}, "height_m"),
        ({"height_m": "1.72"}, "height_m"),
        ({"mass_kg": False}, "mass_kg"),
        ({"mas_level": "1"}, "mas_level"),
        ({"mas_level": True}, "mas_level"),
        ({"mas_level": 1.0}, "mas_level"),
        ({"upper_arm_m": "0.3"}, "upper_arm_m"),
        ({"rom_upper_deg": [100, 120, 60, True, 70, 15, 50]}, "rom_upper_deg"),
        ({"code": 123}, "code"),
    ],
)
def test_patient_fields_are_strict(
    client: TestClient, team: Team, app: FastAPI, changes: dict, field: str
) -> None:
    r = client.post(PATIENTS, json=patient_body(**changes), headers=team.alice.headers)
    assert r.status_code == 422, r.text
    assert field in [e["loc"][1] for e in r.json()["detail"]], r.text
    assert _count(app, Patient) == 0
    pid = _patient(client, team.alice)
    r = client.patch(f"{PATIENTS}/{pid}", json=changes, headers=team.alice.headers)
    assert r.status_code == 422, r.text


def test_integers_stay_accepted_where_a_float_is_meant(client: TestClient, team: Team) -> None:
    pid = _patient(client, team.alice, height_m=2, mass_kg=70)
    r = client.get(f"{PATIENTS}/{pid}", headers=team.alice.headers)
    assert r.json()["height_m"] == 2.0


@pytest.mark.parametrize(
    "entry",
    [
        {"repetitions": "2"},
        {"repetitions": True},
        {"repetitions": 2.0},
        {"speed": True},
        {"speed": "1.0"},
        {"exercise_id": 7},
    ],
)
def test_plan_entries_are_strict(client: TestClient, team: Team, entry: dict) -> None:
    pid = _patient(client, team.alice)
    plan = [{**ELBOW[0], **entry}]
    r = client.post(SESSIONS, json=_session_body(pid, exercises=plan), headers=team.alice.headers)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"][:3] == ["body", "exercises", 0]


@pytest.mark.parametrize(
    "changes",
    [{"assistance": True}, {"assistance": "0.5"}, {"patient_id": "1"}, {"patient_id": True}],
)
def test_session_fields_are_strict(client: TestClient, team: Team, changes: dict) -> None:
    pid = _patient(client, team.alice)
    r = client.post(SESSIONS, json={**_session_body(pid), **changes}, headers=team.alice.headers)
    assert r.status_code == 422, r.text


def test_waypoints_are_strict(client: TestClient, team: Team) -> None:
    for bad in ({"t": True}, {"t": "3"}, {"q": [0, 0, 0, "1.5", 0, 0, 0]}):
        waypoints = [{"t": 0, "q": [0, 0, 0, 1.5, 0, 0, 0]}, {"t": 3, "q": [0, 0, 0, 1, 0, 0, 0]}]
        waypoints[1].update(bad)
        r = client.post(
            EXERCISES, json={"name": "x", "waypoints": waypoints}, headers=team.alice.headers
        )
        assert r.status_code == 422, (bad, r.text)


@pytest.mark.parametrize(
    "digit", ["\u0663", "\uff13", "\u09e9"]
)  # Arabic-Indic, full-width, Bengali 3
def test_csv_numbers_are_ascii_digits_only(client: TestClient, team: Team, digit: str) -> None:
    rows = "t,q1,q2,q3,q4,q5,q6,q7\n0,0,0,0,90,0,0,0\n" + f"{digit},30,40,0,60,0,0,0\n"
    r = client.post(
        f"{EXERCISES}/upload",
        files={"file": ("w.csv", rows.encode())},
        data={"name": "digits", "units": "deg"},
        headers=team.alice.headers,
    )
    assert r.status_code == 422, r.text
    assert "line 3: t not a finite decimal number" in r.text


@pytest.mark.parametrize(
    "query", ["repetitions=\u0663", "repetitions=1_0", "speed=1_0", "speed=\uff11", "speed=nan"]
)
def test_query_numbers_are_ascii_digits_only(client: TestClient, team: Team, query: str) -> None:
    pid = _patient(client, team.alice)
    url = f"{EXERCISES}/elbow-flexion/validate?patient_id={pid}&{query}"
    r = client.post(url, headers=team.alice.headers)
    assert r.status_code == 422, r.text
    ok = client.post(
        f"{EXERCISES}/elbow-flexion/validate?patient_id={pid}&repetitions=1&speed=1.0",
        headers=team.alice.headers,
    )
    assert ok.status_code == 200, ok.text


def test_pages_and_ids_are_ascii_digits_only(client: TestClient, team: Team) -> None:
    pid = _patient(client, team.alice)
    assert client.get(f"{PATIENTS}?limit=1_0", headers=team.alice.headers).status_code == 422
    assert client.get(f"{PATIENTS}?offset=\u0660", headers=team.alice.headers).status_code == 422
    assert client.get(f"{PATIENTS}?limit=10", headers=team.alice.headers).status_code == 200
    assert client.get(f"{PATIENTS}/{pid}", headers=team.alice.headers).status_code == 200
    assert client.get(f"{PATIENTS}/0_{pid}", headers=team.alice.headers).status_code == 422


def test_the_downgrade_refuses_codes_that_two_therapists_share(
    team: Team, app: FastAPI, database_url: str
) -> None:
    """Revision 0004's downgrade would make a shared code a conflict: it stops, saying so."""
    from app.server import migrate

    with app.state.sessionmaker() as db:
        for owner in (team.alice.id, team.bob.id):
            db.add(Patient(**patient_body("PB-001"), therapist_id=owner))
        db.commit()
    with pytest.raises(Exception, match=r"'PB-001'.*Nothing was changed"):
        migrate.downgrade(database_url, "0003")
    assert _count(app, Patient) == 2
