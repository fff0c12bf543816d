"""Property-based runs over the OpenAPI spec (schemathesis 4).

**Per operation** (:func:`test_no_input_gives_a_server_error`): valid and invalid
requests (both generation modes) for every operation, bounded to ``MAX_EXAMPLES``
each, with no example database on disk; whatever the input, never a 5xx. They are sent
in-process to the app, authenticated as an admin who owns a patient (so
``/patients/{id}`` sometimes hits a real record). The ``client`` fixture runs the
lifespan, on a fresh database per operation; schemathesis's own ASGI client is used
unentered, so it never starts a second lifespan.

**Stateful** (:func:`test_chains_of_operations_hold_together`): schemathesis's state
machine chains operations through OpenAPI links, passing real ids from one answer to
the next request: create → get / update / delete, for patients, exercises, sessions and
users. Its links are those schemathesis infers from the schema (response fields named
like path parameters) plus ``LINKS`` below, which inference misses: it takes
``therapist_id`` and ``patient_id`` for references to resources nothing produces
(``Therapist``, ``Patient`` are not the ``…Public`` schemas the API answers with), so
without them no patient would be created and no session planned. The schema is built
from the app object (``app.openapi()``): production serves none (``EXOREHAB_API_DOCS``).
Every answer must be no 5xx, have a documented status and content type, match its
response schema, and keep what schemathesis's stateful checks ask (a deleted resource
is gone; a created one can be read). Bounded: per family of operations (``FAMILIES``)
a number of scenarios of at most ``STATEFUL_STEPS`` calls, on one app and database
(the state carries over, as in use). Sessions are kept to the simulated arm on the
fast clock with one repetition per exercise (``_bounded``: no network, no real-time
minutes of CPU; the generated bodies are otherwise untouched), and are e-stopped at
the end of each scenario.
"""

from __future__ import annotations

import copy
from typing import Any

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, Phase, settings
from hypothesis.errors import Flaky
from schemathesis.checks import not_a_server_error
from schemathesis.python.asgi import ASGIClient
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    ensure_resource_availability,
    response_schema_conformance,
    status_code_conformance,
    use_after_free,
)

from app.server import Settings, create_app
from app.server.models import User

from .conftest import add_user, patient_body, token_headers
from .test_exercises import _reach

MAX_EXAMPLES = 25  # per operation; with shrinking on failure only
REQUEST_TIMEOUT_S = 10.0  # a request that hangs fails the test instead of stalling it


@pytest.fixture
def admin_headers(client: TestClient) -> dict[str, str]:
    headers = token_headers(client.app, add_user(client.app, "fuzz-admin", "admin"))
    r = client.post("/api/v1/patients", json=patient_body(), headers=headers)
    assert r.status_code == 201
    return headers


# The spec does not depend on settings: build it without their side effects (no data
# directory, no key file) at collection; each test then runs against its own app.
schema = schemathesis.openapi.from_dict(create_app(Settings.model_construct()).openapi())


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=list(HealthCheck),
)
def test_no_input_gives_a_server_error(case, client, admin_headers):
    response = case.call(
        base_url="http://testserver",
        session=ASGIClient(client.app),
        headers=admin_headers,
        timeout=REQUEST_TIMEOUT_S,
    )
    case.validate_response(response, checks=[not_a_server_error])


# -- stateful: chains of operations through OpenAPI links ----------------------------

STATEFUL_STEPS = 12  # calls per scenario at most
# a bound, not a measure: a session action waits up to 12 s for the runtime's answer
# (app.runtime.manager), and a start spawns a control process; on a loaded machine
STATEFUL_TIMEOUT_S = 60.0
MAX_RUNS = 10  # state machine runs to reach a family's scenarios (see the test)
P = "/api/v1"


def _ref(method: str, path: str) -> str:
    """An ``operationRef`` to ``method path`` of this document (JSON pointer)."""
    return "#/paths/" + path.replace("~", "~0").replace("/", "~1") + "/" + method


# (source operation, its status, link name, target operation, link fields): the links
# inference misses (see the module's docstring). A link's ``requestBody`` replaces the
# generated body (most of the time: schemathesis still explores generated ones), so the
# chains also create records the domain checks accept (a patient the device fits, an
# exercise inside the device limits), which random bodies almost never are; their
# codes and names take the id of the answer they follow, so they do not collide.
# "merge_body" merges ``requestBody`` into the generated body instead.
_MERGE = {"x-schemathesis": {"merge_body": True}}
_PASSWORD = "quartz lantern meadow orbit 7"


def _patient(code: str, therapist: str | None = None) -> dict[str, Any]:
    body = patient_body(code)
    return {**body, "therapist_id": therapist} if therapist else body


def _session(patient: str, exercise: Any = "elbow-flexion") -> dict[str, Any]:
    plan = [{"exercise_id": exercise, "repetitions": 1}]
    return {"patient_id": patient, "mode": "passive", "exercises": plan, "clock": "fast"}


LINKS: list[tuple[str, str, str, str, dict[str, Any]]] = [
    # users: one made from the admin's own record, then one from each new one
    (
        "get /users/me",
        "200",
        "NewUser",
        "post /users",
        {
            "requestBody": {
                "username": "sf-me{$response.body#/id}",
                "password": _PASSWORD,
                "role": "therapist",
            }
        },
    ),
    (
        "post /users",
        "201",
        "NextUser",
        "post /users",
        {
            "requestBody": {
                "username": "sf-u{$response.body#/id}",
                "password": _PASSWORD,
                "role": "therapist",
            }
        },
    ),
    # patients: of the admin, of a new user, then one from each new one
    (
        "get /users/me",
        "200",
        "NewPatient",
        "post /patients",
        {"requestBody": _patient("SF-ME{$response.body#/id}")},
    ),
    (
        "post /users",
        "201",
        "NewPatientOfUser",
        "post /patients",
        {"requestBody": _patient("SF-U{$response.body#/id}", "$response.body#/id")},
    ),
    (
        "post /patients",
        "201",
        "NextPatient",
        "post /patients",
        {"requestBody": _patient("SF-P{$response.body#/id}")},
    ),
    (
        "post /patients",
        "201",
        "ChangePatient",
        "patch /patients/{patient_id}",
        {
            "parameters": {"path.patient_id": "$response.body#/id"},
            "requestBody": {"notes": "changed by a chain", "mas_level": 2},
        },
    ),
    # exercises: a custom one, inside the device limits
    (
        "get /users/me",
        "200",
        "NewExercise",
        "post /exercises",
        {"requestBody": _reach("sf-{$response.body#/id}")},
    ),
    (
        "post /exercises",
        "201",
        "ValidateNewExercise",
        "post /exercises/{exercise_id}/validate",
        {"parameters": {"path.exercise_id": "$response.body#/id"}},
    ),
    (
        "post /exercises",
        "201",
        "ExerciseViewToken",
        "post /exercises/{exercise_id}/view-token",
        {"parameters": {"path.exercise_id": "$response.body#/id"}},
    ),
    (
        "post /exercises",
        "201",
        "NewSessionOnNewExercise",
        "post /sessions",
        {"requestBody": {"exercises": [{"exercise_id": "$response.body#/id"}]}, **_MERGE},
    ),
    # sessions: of a patient just made or listed; then its actions, events, view token
    (
        "post /patients",
        "201",
        "NewSession",
        "post /sessions",
        {"requestBody": _session("$response.body#/id")},
    ),
    (
        "get /patients",
        "200",
        "NewSessionOfListed",
        "post /sessions",
        {"requestBody": _session("$response.body#/items/*/id")},
    ),
    *[
        (
            "post /sessions",
            "201",
            f"Session{a.title()}",
            "post /sessions/{session_id}/{action}",
            {"parameters": {"path.session_id": "$response.body#/id", "path.action": a}},
        )
        for a in ("start", "pause", "resume", "stop", "estop", "rearm")
    ],
    (
        "post /sessions/{session_id}/{action}",
        "200",
        "NextAction",
        "post /sessions/{session_id}/{action}",
        {"parameters": {"path.session_id": "$response.body#/id", "path.action": "estop"}},
    ),
    *[
        (
            "get /sessions",
            "200",
            f"ListedSession{a.title()}",
            "post /sessions/{session_id}/{action}",
            {"parameters": {"path.session_id": "$response.body#/items/*/id", "path.action": a}},
        )
        for a in ("start", "estop")
    ],
    # users: deactivate a new one, reactivate a listed one
    (
        "post /users",
        "201",
        "DeactivateUser",
        "patch /users/{user_id}",
        {"parameters": {"path.user_id": "$response.body#/id"}, "requestBody": {"active": False}},
    ),
    (
        "get /users",
        "200",
        "ReactivateUser",
        "patch /users/{user_id}",
        {
            "parameters": {"path.user_id": "$response.body#/items/*/id"},
            "requestBody": {"active": True},
        },
    ),
    (
        "post /sessions",
        "201",
        "SessionEvents",
        "get /sessions/{session_id}/events",
        {"parameters": {"path.session_id": "$response.body#/id"}},
    ),
    (
        "post /sessions",
        "201",
        "SessionViewToken",
        "post /sessions/{session_id}/view-token",
        {"parameters": {"path.session_id": "$response.body#/id"}},
    ),
]


def _with_links(spec: dict[str, Any]) -> dict[str, Any]:
    spec = copy.deepcopy(spec)
    for source, status, name, target, fields in LINKS:
        method, path = source.split(" ", 1)
        t_method, t_path = target.split(" ", 1)
        assert P + t_path in spec["paths"] and t_method in spec["paths"][P + t_path], target
        response = spec["paths"][P + path][method]["responses"][status]
        link = {"operationRef": _ref(t_method, P + t_path), **copy.deepcopy(fields)}
        response.setdefault("links", {})[name] = link
    return spec


stateful_schema = schemathesis.openapi.from_dict(
    _with_links(create_app(Settings.model_construct()).openapi())
)
STATEFUL_CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
    use_after_free,
    ensure_resource_availability,
]
# what the chains must have reached at least once (a 2xx), or the run proves little
# The state machine draws its next call among all the rules it has (one per link, one
# per root); over the whole API that is some ninety, and a chain of three links in a
# few hundred calls is then a matter of luck. So the API is run in families of
# operations that work on each other, each a state machine of its own; together they
# hold every operation that takes an id, and /users/me (a root whose links create the
# first records) is in each. Per family: (paths, scenarios, what its chains must have
# reached with a 2xx at least once: otherwise the run proved little).
_ME = r"|users/me$"
FAMILIES: dict[str, tuple[str, int, list[str]]] = {
    "patients-sessions": (
        rf"^/api/v1/(patients|sessions{_ME})",
        80,
        # reached in every run measured (2 to 22 times each); creating a session, its
        # actions and changing a patient are drawn too, but only 0 to 3 times a run
        # within this budget: not required (they would make the test flaky)
        [
            "POST /api/v1/patients",
            "GET /api/v1/patients/{patient_id}",
            "DELETE /api/v1/patients/{patient_id}",
            "GET /api/v1/sessions/{session_id}",
            "GET /api/v1/sessions/{session_id}/metrics",
        ],
    ),
    "users-audit": (
        r"^/api/v1/(users|audit|auth)",
        30,
        ["POST /api/v1/users", "GET /api/v1/users/{user_id}", "PATCH /api/v1/users/{user_id}"],
    ),
    "exercises": (
        rf"^/api/v1/(exercises{_ME})",
        40,
        [
            "POST /api/v1/exercises",
            "GET /api/v1/exercises/{exercise_id}",
            "DELETE /api/v1/exercises/{exercise_id}",
        ],
    ),
}


def _bounded(case: Any) -> None:
    """A session the test can afford: the simulated arm (no network), the fast clock,
    one repetition per exercise. Only sessions' bodies are touched, only when they are
    objects (an invalid body of another type goes as generated)."""
    if case.operation.label != "POST /api/v1/sessions" or not isinstance(case.body, dict):
        return
    case.body["plant"] = {"kind": "sim"}
    case.body["clock"] = "fast"
    for entry in case.body.get("exercises") or []:
        if isinstance(entry, dict):
            entry["repetitions"] = 1


def _restore_admin(app: Any, user_id: int) -> dict[str, str]:
    """The fuzzing admin active and an admin again (a scenario may demote or deactivate
    it through PATCH /users/{id}), with a fresh token."""
    with app.state.sessionmaker() as session:
        user = session.get(User, user_id)
        assert user is not None
        user.role, user.active = "admin", True
        session.commit()
    return token_headers(app, user_id)


def _seed(client: TestClient, headers: dict[str, str]) -> None:
    """What a clinic has on its first day, so that the lists' links reach records from
    the first step (they carry over from scenario to scenario, and chains add more): a
    therapist, patients, a custom exercise, an idle session."""
    add_user(client.app, "seed-therapist", "therapist")
    patients = []
    for i in range(3):
        r = client.post(f"{P}/patients", json=_patient(f"SEED-{i}"), headers=headers)
        assert r.status_code == 201, r.text
        patients.append(r.json()["id"])
    r = client.post(f"{P}/exercises", json=_reach("seed"), headers=headers)
    assert r.status_code == 201, r.text
    r = client.post(f"{P}/sessions", json=_session(patients[0]), headers=headers)
    assert r.status_code == 201, r.text


@pytest.mark.parametrize("family", list(FAMILIES))
def test_chains_of_operations_hold_together(client: TestClient, family: str) -> None:
    paths, scenarios, must_reach = FAMILIES[family]
    app = client.app
    admin_id = add_user(app, "fuzz-admin", "admin")
    _seed(client, _restore_admin(app, admin_id))
    http = ASGIClient(app)
    reached: dict[str, int] = {}
    failures: list[str] = []
    done = [0]  # scenarios run to their end
    base = stateful_schema.include(path_regex=paths).as_state_machine()

    class Chains(base):  # type: ignore[misc, valid-type]
        def setup(self) -> None:
            self.headers = _restore_admin(app, admin_id)
            self.sessions: list[int] = []

        def step(self, input: Any) -> Any:
            try:
                return super().step(input)
            except BaseException as e:  # the first one, as found (replays may differ)
                failures.append(f"{input.case.operation.label}: {e}")
                raise

        def before_call(self, case: Any) -> None:
            _bounded(case)

        def get_call_kwargs(self, case: Any) -> dict[str, Any]:
            return {
                "base_url": "http://testserver",
                "session": http,
                "headers": self.headers,
                "timeout": STATEFUL_TIMEOUT_S,
            }

        def after_call(self, response: Any, case: Any) -> None:
            super().after_call(response, case)
            label = case.operation.label
            if 200 <= response.status_code < 300:
                reached[label] = reached.get(label, 0) + 1
            if label == "POST /api/v1/sessions" and response.status_code == 201:
                self.sessions.append(int(response.json()["id"]))

        def validate_response(
            self, response: Any, case: Any, additional_checks: Any = None, **kwargs: Any
        ) -> None:
            case.validate_response(
                response,
                checks=STATEFUL_CHECKS,
                transport_kwargs=kwargs or None,
                recorder=self.recorder,
            )

        def teardown(self) -> None:
            done[0] += 1
            headers = _restore_admin(app, admin_id)
            for sid in self.sessions:  # nothing left moving once the scenario is over
                r = client.post(f"{P}/sessions/{sid}/estop", headers=headers)
                if r.status_code != 200:
                    failures.append(f"e-stop of session {sid}: {r.status_code} {r.text}")

    runs = 0
    while done[0] < scenarios and runs < MAX_RUNS:
        runs += 1
        try:
            Chains.run(
                settings=settings(
                    max_examples=scenarios - done[0],
                    stateful_step_count=STATEFUL_STEPS,
                    deadline=None,
                    database=None,
                    derandomize=True,  # the same draws, given the same answers
                    # no shrinking: the server's state carries over, so a replay is not
                    # the same run; a failure is reported as first found
                    phases=[Phase.generate],
                    report_multiple_bugs=False,
                    suppress_health_check=list(HealthCheck),
                )
            )
        except Flaky:
            # hypothesis noticed a choice leading elsewhere than the last time (the
            # server's state differs): as schemathesis's own runner does, a new run
            # goes on from here, unless a check failed
            if failures:
                break
        except BaseException:  # a check's FailureGroup is a BaseExceptionGroup
            if not failures:
                raise
            break
    if failures:
        pytest.fail("the first failure of the chains:\n" + failures[0], pytrace=False)
    assert not failures, failures
    missing = [label for label in must_reach if not reached.get(label)]
    assert not missing, f"no chain reached these with a 2xx: {missing}; reached: {reached}"
