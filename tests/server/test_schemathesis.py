"""Property-based runs over the OpenAPI spec (schemathesis 4).

**Per operation** (:func:`test_no_input_gives_a_server_error`): valid and invalid
requests (both generation modes) for every operation, bounded to ``MAX_EXAMPLES``
each (assessments on the fast clock: ``_fast_assessment``), with no example database
on disk; whatever the input, never a 5xx. They are sent in-process to the app,
authenticated as an admin who owns a patient (so ``/patients/{id}`` sometimes hits a
real record). The ``client`` fixture runs the lifespan, on a fresh database per
operation; schemathesis's own ASGI client is used unentered, so it never starts a
second lifespan.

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

**Coverage**: what the chains of sessions must reach on every run (``SESSION_GOALS``:
creating a session, 201; each of its six actions, its reads and its view token, each
with a 2xx on a real session) is counted, per operation, action, real session or not
and status class (``Coverage``), and the test fails where one was never reached.
Random choices alone reach them 0 to 3 times a run within this budget, so while some
are missing, the scenarios' steps go there first (the tour, ``Chains``, at most
``TOUR_SCENARIOS`` scenarios): through the same rules, links and generated inputs as
any other step, only the choice of the next rule is the tour's (a patient and a session
come from ``LINKS`` with whole bodies, then each action from the answer before, in an
order the session's states allow: ``_next_action``). A link taken away, the goals it
led to fail, by name. A family's ``must_reach`` (each operation with a 2xx at least
once) becomes the tour's goal as well once the session goals are met, or where there
are none: left to the draws, the same seed reached a family's read of what it made 6
times in one process and never in another (the draws also follow the process's state:
importing other test modules first changed them).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import inspect
import re
from collections import Counter, deque
from typing import Any

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, Phase, seed, settings
from hypothesis.errors import Flaky
from hypothesis.stateful import RULE_MARKER
from schemathesis.checks import not_a_server_error
from schemathesis.core import NotSet
from schemathesis.generation.stateful.state_machine import normalize_name
from schemathesis.python.asgi import ASGIClient
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    ensure_resource_availability,
    response_schema_conformance,
    status_code_conformance,
    use_after_free,
)

from app.runtime.states import ACTIONS, EXPECT
from app.server import Settings, create_app
from app.server.models import User

from .conftest import add_user, patient_body, token_headers
from .test_exercises import _reach

MAX_EXAMPLES = 25  # per operation; with shrinking on failure only
REQUEST_TIMEOUT_S = 10.0  # a request that hangs fails the test instead of stalling it
LAUNCH_TIMEOUT_S = 120.0
"""An operation that answers once a control process runs (an assessment, a teach run)
waits up to the runtime's own bound on arming (``RuntimeManager.launch``): measured
here at load 10–15, one took 4–13 s to start (spawn and imports)."""
LAUNCHING = ("/assessments", "/teach")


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
    _fast_assessment(case)
    launches = case.method == "POST" and case.operation.path.endswith(LAUNCHING)
    response = case.call(
        base_url="http://testserver",
        session=ASGIClient(client.app),
        headers=admin_headers,
        timeout=LAUNCH_TIMEOUT_S if launches else REQUEST_TIMEOUT_S,
    )
    case.validate_response(response, checks=[not_a_server_error])


# -- stateful: chains of operations through OpenAPI links ----------------------------

STATEFUL_STEPS = 12  # calls per scenario at most
# a bound, not a measure: a session action waits up to 12 s for the runtime's answer
# (app.runtime.manager), and a start spawns a control process; on a loaded machine
STATEFUL_TIMEOUT_S = 60.0
MAX_RUNS = 10  # state machine runs to reach a family's scenarios (see the test)
# the draws' seed (hypothesis's @seed on the state machine; it wins over derandomize,
# which seeds from the machine's source: an edit of the class changed every draw)
STATEFUL_SEED = 11
P = "/api/v1"


def _ref(method: str, path: str) -> str:
    """An ``operationRef`` to ``method path`` of this document (JSON pointer)."""
    return "#/paths/" + path.replace("~", "~0").replace("/", "~1") + "/" + method


# (source operation, its status, link name, target operation, link fields): the links
# inference misses (see the module's docstring). A link's ``requestBody`` is merged
# into the generated body, each of its fields with probability 0.85 (schemathesis 4's
# default, "merge_body"; the other fields stay as generated), so the chains also create
# records the domain checks accept (a patient the device fits, an exercise inside the
# device limits), which random bodies almost never are; their codes and names take the
# id of the answer they follow, so they do not collide. With "merge_body" false, the
# link's body replaces the generated one instead (with probability 0.85, the rest of the
# time the body goes as generated): the tour's links (SESSION_GOALS), which must create
# a patient and a session in every scenario they start.
_MERGE = {"x-schemathesis": {"merge_body": True}}
_WHOLE = {"x-schemathesis": {"merge_body": False}}
# a patient code of each answer's own: its request id (x-request-id, 32 hex digits), of
# which the last 28 (a code has at most 32 characters)
_ANSWER_CODE = r"SF-R{$response.header.x-request-id#regex:^\w\w\w\w(\w+)$}"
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
        # read back what was made (the family's goal): as a link of its own, not left to
        # the draws (CI runs 54 and 55 never reached it with a 2xx on the loaded VM)
        "post /exercises",
        "201",
        "ReadNewExercise",
        "get /exercises/{exercise_id}",
        {"parameters": {"path.exercise_id": "$response.body#/id"}},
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
    # the tour's: a patient and a session, whole (see _WHOLE)
    (
        "get /users/me",
        "200",
        "AdmitPatient",
        "post /patients",
        {"requestBody": _patient(_ANSWER_CODE), **_WHOLE},
    ),
    (
        "post /patients",
        "201",
        "PlanSession",
        "post /sessions",
        {"requestBody": _session("$response.body#/id"), **_WHOLE},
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
    # the chain of actions, each from the answer of the one before (inference gives the
    # per-session GETs from it, not the actions, the events or the view token)
    *[
        (
            "post /sessions/{session_id}/{action}",
            "200",
            f"Then{a.title()}",
            "post /sessions/{session_id}/{action}",
            {"parameters": {"path.session_id": "$response.body#/id", "path.action": a}},
        )
        for a in ("start", "pause", "resume", "stop", "rearm")
    ],
    (
        "post /sessions/{session_id}/{action}",
        "200",
        "ActionEvents",
        "get /sessions/{session_id}/events",
        {"parameters": {"path.session_id": "$response.body#/id"}},
    ),
    (
        "post /sessions/{session_id}/{action}",
        "200",
        "ActionViewToken",
        "post /sessions/{session_id}/view-token",
        {"parameters": {"path.session_id": "$response.body#/id"}},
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
        # without a patient's progress (its own family below): its answers list the
        # patient's sessions, and with it in this machine the steered tour no longer
        # reached resume, stop and rearm on its own session (measured on the course-of-
        # therapy branch: 3 goals missed in 24 steered scenarios; without it, none)
        rf"^/api/v1/(?!patients/{{patient_id}}/progress)(patients|sessions{_ME})",
        80,
        # reached in every run measured (2 to 22 times each); creating a session, its
        # actions and its reads are drawn too, but only 0 to 3 times a run within this
        # budget: they are required through the tour instead (SESSION_GOALS)
        [
            "POST /api/v1/patients",
            "GET /api/v1/patients/{patient_id}",
            "DELETE /api/v1/patients/{patient_id}",
            "GET /api/v1/sessions/{session_id}",
            "GET /api/v1/sessions/{session_id}/metrics",
        ],
    ),
    "progress": (
        rf"^/api/v1/(patients$|patients/{{patient_id}}($|/progress)|sessions${_ME})",
        20,
        ["POST /api/v1/patients", "GET /api/v1/patients/{patient_id}/progress"],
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


def _fast_assessment(case: Any) -> None:
    """An assessment or a teach run on the fast clock (a body that is an object only).
    Real-time runs pile up past the control computer's capacity
    (``EXOREHAB_MAX_REALTIME_SESSIONS``), whose documented answer is a 503: a run found
    that for ``POST /patients/{id}/assessments``, whose clock defaults to real time. A
    teach run records for 2 s (its default is a minute)."""
    if not isinstance(case.body, dict):
        return
    if case.operation.label == f"POST {P}/patients/{{patient_id}}/assessments":
        case.body["clock"] = "fast"
    elif case.operation.label == f"POST {P}/patients/{{patient_id}}/teach":
        case.body["clock"] = "fast"
        case.body["duration_s"] = 2.0


def _bounded(case: Any) -> None:
    """A session the test can afford: the simulated arm (no network), the fast clock,
    one repetition per exercise; an assessment on the fast clock. Only these bodies are
    touched, only when they are objects (an invalid body of another type goes as
    generated)."""
    _fast_assessment(case)
    if case.operation.label != f"POST {P}/sessions" or not isinstance(case.body, dict):
        return
    case.body["plant"] = {"kind": "sim"}
    case.body["clock"] = "fast"
    for entry in case.body.get("exercises") or []:
        if isinstance(entry, dict):
            entry["repetitions"] = 1


# -- what the sessions' chains must cover on every run, and the tour that gets there ----

Goal = tuple[str, str | None]  # (operation, its action: for the session actions only)
SESSION = P + "/sessions/{session_id}"
CREATE = f"POST {P}/sessions"
ACT = f"POST {SESSION}/{{action}}"
TELEMETRY = f"GET {SESSION}/telemetry"
# each with a 2xx at least once a run, on a real session (one a chain created, or the
# seed's): creating one (201), every action, every per-session read and its view token
SESSION_GOALS: list[Goal] = [
    (CREATE, None),
    *[(ACT, a) for a in ACTIONS],
    (f"GET {SESSION}", None),
    (f"GET {SESSION}/events", None),
    (f"GET {SESSION}/metrics", None),
    (TELEMETRY, None),
    (f"POST {SESSION}/view-token", None),
]
MUST_COVER: dict[str, list[Goal]] = {"patients-sessions": SESSION_GOALS}
TOUR_SCENARIOS = 24  # scenarios steered at most per test


class Coverage:
    """What the state machine called: per (operation, action, on a real session, status
    class), the number of calls. Sessions are real once created (201)."""

    def __init__(self, sessions: list[int]) -> None:
        self.calls: Counter[tuple[str, str | None, bool, str]] = Counter()
        self.sessions = set(sessions)

    def record(self, case: Any, response: Any) -> None:
        label, path = case.operation.label, case.path_parameters or {}
        if label == CREATE and response.status_code == 201:
            self.sessions.add(int(response.json()["id"]))
        sid = path.get("session_id")
        real = (
            response.status_code == 201
            if label == CREATE
            else type(sid) is int and sid in self.sessions
        )
        action = path.get("action") if label == ACT else None
        self.calls[(label, action, real, f"{response.status_code // 100}xx")] += 1

    def covered(self, goal: Goal) -> bool:
        return self.calls[(*goal, True, "2xx")] > 0

    def summary(self) -> str:
        return "; ".join(
            f"{label}{f' [{action}]' if action else ''}{' (real)' if real else ''} {status}: {n}"
            for (label, action, real, status), n in sorted(self._by_goal().items(), key=str)
            if "/sessions" in label
        )

    def _by_goal(self) -> Counter[tuple[str, str | None, bool, str]]:
        out: Counter[tuple[str, str | None, bool, str]] = Counter()
        for (label, action, real, status), n in self.calls.items():
            other = label == ACT and action not in ACTIONS
            out[(label, "another" if other else action, real, status)] += n
        return out


@dataclasses.dataclass(frozen=True)
class _Link:
    """A rule of the generated state machine: the call of ``target``, from an answer of
    ``source`` (in ``bundle``), or a root (``source`` None) with generated input."""

    rule: str
    target: str
    source: str | None = None
    bundle: str | None = None
    action: str | None = None  # the session action it asks for, if a literal one
    # the call is what the link says: no value picked from a list (a list's session may
    # be any session), and a body, if any, the link's whole (not merged)
    sure: bool = True


def _needs_nothing(label: str) -> bool:
    return label.startswith("GET ") and "{" not in label


def _links(machine: Any) -> list[_Link]:
    """The rules of ``machine`` (schemathesis names them after their links)."""
    # a root takes nothing from an answer: sure when it needs nothing (a list's GET)
    out = [
        _Link(normalize_name(f"RANDOM -> {label}"), label, sure=_needs_nothing(label))
        for label in machine._root_labels
    ]
    for label, transitions in machine._transitions.operations.items():
        for link in transitions.incoming:
            params = {p.name: p.expression for p in link.parameters}
            action = params.get("action") if label == ACT else None
            body = None if isinstance(link.body, NotSet) else link.body
            picked = "/*" in repr([*params.values(), body])
            out.append(
                _Link(
                    normalize_name(link.full_name),
                    label,
                    link.source.label,
                    f"{link.source.label} -> {link.status_code}",
                    action if action in ACTIONS else None,
                    not picked and (body is None or not link.merge_body),
                )
            )
    rules = {name for name, f in inspect.getmembers(machine) if hasattr(f, RULE_MARKER)}
    assert {link.rule for link in out} <= rules, "schemathesis names its rules otherwise"
    return out


def _candidates(links: list[_Link], goal: Goal) -> list[_Link]:
    """The links that call ``goal`` (for an action, that one)."""
    op, action = goal
    return [link for link in links if link.target == op and link.action == action]


NO_PROCESS = ("idle", "completed", "aborted")  # where an e-stop changes nothing


def _next_action(state: str | None, wanted: set[str], possible: set[str]) -> str | None:
    """The first action of the shortest way from ``state`` to one of ``wanted``, through
    actions of ``possible``: each where app.runtime.states allows it, ending where it
    usually does (start → running, pause → paused, stop and estop → stopped, rearm →
    armed), except that an e-stop without a control process changes nothing and that a
    running session is not stopped (a short one ends on its own first, often within a
    second: it is paused or re-armed, then stopped)."""
    ways: deque[tuple[str | None, str | None]] = deque([(state, None)])
    seen = {state}
    while ways:
        now, first = ways.popleft()
        for action in ACTIONS:
            if action not in possible or now not in ACTIONS[action]:
                continue
            if action == "stop" and now == "running":
                continue
            if action in wanted:
                return first or action
            after = now if action == "estop" and now in NO_PROCESS else EXPECT[action][0]
            if after not in seen:
                seen.add(after)
                ways.append((after, first or action))
    return None


def _steered(f: Any) -> Any:
    """``f``'s rule, valid only where the tour steers while it steers; otherwise valid
    where schemathesis's own preconditions say. The tour's choice replaces those: they
    cap the calls from one operation to another at two a scenario, and a chain of six
    actions goes from an action's answer to the next action."""
    rule = getattr(f, RULE_MARKER)
    own, name = rule.preconditions, rule.function.__name__

    def steered(machine: Any) -> bool:
        steer = machine.steer()
        return all(p(machine) for p in own) if steer is None else name in steer

    @functools.wraps(f)
    def step(self: Any, **kwargs: Any) -> Any:  # what carries the rule (hypothesis calls
        return f(self, **kwargs)  # the rule's own function)

    new = dataclasses.replace(rule, preconditions=(steered,))
    new.bundles = rule.bundles  # what it draws from (schemathesis sets them, not hypothesis)
    setattr(step, RULE_MARKER, new)
    return step


def _restore_admin(app: Any, user_id: int) -> dict[str, str]:
    """The fuzzing admin active and an admin again (a scenario may demote or deactivate
    it through PATCH /users/{id}), with a fresh token."""
    with app.state.sessionmaker() as session:
        user = session.get(User, user_id)
        assert user is not None
        user.role, user.active = "admin", True
        session.commit()
    return token_headers(app, user_id)


def _seed(client: TestClient, headers: dict[str, str]) -> int:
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
    return int(r.json()["id"])


@pytest.mark.parametrize("family", list(FAMILIES))
def test_chains_of_operations_hold_together(client: TestClient, family: str) -> None:
    paths, scenarios, must_reach = FAMILIES[family]
    must_cover = MUST_COVER.get(family, [])
    app = client.app
    admin_id = add_user(app, "fuzz-admin", "admin")
    coverage = Coverage([_seed(client, _restore_admin(app, admin_id))])
    http = ASGIClient(app)
    reached: dict[str, int] = {}
    failures: list[str] = []
    done = [0]  # scenarios run to their end
    tours = [0]  # scenarios steered
    family = stateful_schema.include(path_regex=paths)
    if "users|" not in paths:
        # /users/me is each family's root for its GET (its links create the first
        # records); changing one's own language (PATCH) is the users family's, and as
        # one more rule in every machine it drew calls away from their chains (a CI
        # run's exercises family then never reached GET /exercises/{id} with a 2xx)
        family = family.exclude(method="PATCH", path_regex=r"/users/me$")
    base = family.as_state_machine()
    links = _links(base)
    linked = [goal for goal in must_cover if _candidates(links, goal)]
    # what must_reach asks, as the tour's goals too once the session goals are done
    # or where there are none: left to the draws, a family's read of what it made was
    # reached 0 to 6 times in ~500 calls, depending on nothing but the process's state
    # (the exercises family never reached GET /exercises/{id} with a 2xx when this
    # module was collected after tests/deploy, on every run; alone, 6 times a run)
    to_reach: list[Goal] = [(label, None) for label in must_reach]
    to_reach = [goal for goal in to_reach if _candidates(links, goal)]

    def unreached() -> list[Goal]:
        return [goal for goal in to_reach if not reached.get(goal[0])]

    def tour_done() -> bool:
        return all(map(coverage.covered, linked)) and not unreached()

    actions = {action for op, action in linked if op == ACT and action}

    class Chains(base):  # type: ignore[misc, valid-type]
        """The chains. While some of ``must_cover`` (then of ``must_reach``) is missing
        (at most TOUR_SCENARIOS scenarios), a scenario's steps go there first (the
        tour) through the same rules, links and generated inputs as any other step:
        only the choice of the next rule is the tour's (:func:`_steered`). The tour
        follows one session of its own, the scenario's first created, by its state as
        its answers give it."""

        def setup(self) -> None:
            self.headers = _restore_admin(app, admin_id)
            self.sessions: list[int] = []
            self.touring = tours[0] < TOUR_SCENARIOS and not tour_done()
            self.calls = 0  # in this scenario (hypothesis rejects some before their first)
            self.sid: int | None = None  # the tour's session
            self.state: str | None = None
            self.started = False  # by the tour: it has telemetry
            self._steer: frozenset[str] | None = None
            self._planned = False

        def steer(self) -> frozenset[str] | None:
            """The rules the tour allows at this step; None: not steering."""
            if not self._planned:
                self._steer, self._planned = self._plan(), True
            return self._steer

        def _plan(self) -> frozenset[str] | None:
            wanted = [goal for goal in linked if not coverage.covered(goal)]
            rules = self._ready(self._towards(wanted)) if self.touring and wanted else None
            if not rules and self.touring:  # then what must_reach still lacks, in order
                goal = unreached()[:1]  # (one at a time: a DELETE before the read, and
                # the read gives the 404 it should)
                rules = self._ready(goal, random_roots=False) or self._ready(goal)
            if not rules:  # all covered, or nothing to call towards them: free from here
                self.touring = False
                return None
            return rules

        def _towards(self, wanted: list[Goal]) -> list[Goal]:
            """The calls the tour makes next (none: it can do no more)."""
            reads = [g for g in wanted if g[0] not in (CREATE, ACT)]
            asked = {action for op, action in wanted if op == ACT and action}
            if (TELEMETRY, None) in wanted and not self.started:
                asked.add("start")  # telemetry needs a control process
            # what a new session would give: reads, its creation, an action
            fresh = bool(reads) or (CREATE, None) in wanted
            fresh = fresh or _next_action("idle", asked, actions) is not None
            if self.sid is None:
                return [(CREATE, None)] if fresh else []
            if not self.started:
                reads = [g for g in reads if g[0] != TELEMETRY]
            if reads and self.state != "running":  # a running session's action first
                return reads  # (a short one ends soon)
            action = _next_action(self.state, asked, actions)
            if action or reads:
                return [(ACT, action)] if action else reads
            if fresh:
                self.sid = None  # this one can give no more (it completed): a new one
                return [(CREATE, None)]
            return []

        def _ready(self, goals: list[Goal], random_roots: bool = True) -> frozenset[str]:
            """The rules that call ``goals`` and have their input (an answer to take it
            from; a root has it always); otherwise those that would give it them,
            nearest first. Sure links only, where there are any. Without
            ``random_roots``, no root that needs an input (a generated body or id,
            which the API mostly refuses: 91 of 117 random POST /exercises in one run),
            only links and the roots that need nothing."""
            frontier = [link for goal in goals for link in _candidates(links, goal)]
            seen: set[str] = set()
            while frontier:
                if not random_roots:
                    frontier = [ln for ln in frontier if ln.source or _needs_nothing(ln.target)]
                frontier = [ln for ln in frontier if ln.sure] or frontier
                ready = {ln.rule for ln in frontier if ln.bundle is None or self.bundle(ln.bundle)}
                if ready:
                    return frozenset(ready)
                sources = {ln.source for ln in frontier if ln.source} - seen
                seen |= sources
                frontier = [link for link in links if link.target in sources]
            return frozenset()

        def _observe(self, case: Any, response: Any) -> None:
            """The tour's session and its state, from the answers."""
            label, status = case.operation.label, response.status_code
            if label == CREATE and status == 201 and self.sid is None:
                self.sid, self.state, self.started = response.json()["id"], "idle", False
                return
            if self.sid is None or (case.path_parameters or {}).get("session_id") != self.sid:
                return
            try:
                body = response.json()
            except ValueError:  # CSV, Parquet
                return
            if not isinstance(body, dict):
                return
            if status < 300 and isinstance(body.get("state"), str):
                self.state = body["state"]
            elif status == 409:  # "cannot pause a session that is completed; …"
                said = re.search(r"that is (\w+)", str(body.get("detail")))
                self.state = said.group(1) if said else self.state
            if label == ACT and status < 300:
                self.started |= case.path_parameters["action"] in ("start", "rearm")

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
            coverage.record(case, response)
            self.calls += 1
            tours[0] += self.touring and self.calls == 1
            if self.touring:
                self._observe(case, response)
            self._planned = False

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

    for name, f in inspect.getmembers(base):
        if hasattr(f, RULE_MARKER):
            setattr(Chains, name, _steered(f))
    seed(STATEFUL_SEED)(Chains)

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
    gaps = [goal for goal in must_cover if not coverage.covered(goal)]
    unlinked = [goal for goal in must_cover if goal not in linked]
    assert not gaps, (
        f"no chain reached these on a real session with a 2xx: {gaps} (no link leads to "
        f"{unlinked}; {tours[0]} scenarios steered, {done[0]} run in {runs} runs); "
        f"calls: {coverage.summary()}"
    )
