"""Fixtures of the server tests: a real database per test, and the app with its lifespan.

- ``database_url`` is a fresh SQLite file in ``tmp_path``; when ``EXOREHAB_TEST_PG_URL``
  is set, every test runs a second time on PostgreSQL, in a schema of its own
  (``search_path``), dropped afterwards.
- ``client`` is ``with TestClient(create_app(settings))``, so the lifespan (migrations,
  engine) runs as in production. Users are created directly in the database; logging
  in goes through the API.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import create_engine
from sqlalchemy.engine import make_url
from starlette.websockets import WebSocketDisconnect

from app.server import Settings, create_app
from app.server.models import User
from app.server.security import create_access_token, hash_password

PG_URL = os.environ.get("EXOREHAB_TEST_PG_URL", "")
BACKENDS = ["sqlite", "postgresql"] if PG_URL else ["sqlite"]
PASSWORD = "correct horse battery staple"


@pytest.fixture(autouse=True)
def _no_exorehab_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """The machine's EXOREHAB_* variables must not leak into the settings under test."""
    for name in list(os.environ):
        if name.startswith("EXOREHAB_") and name != "EXOREHAB_TEST_PG_URL":
            monkeypatch.delenv(name)


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'exorehab.db'}"
        return
    schema = f"test_{uuid.uuid4().hex[:16]}"
    admin = create_engine(PG_URL)
    try:
        with admin.begin() as conn:
            conn.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
        url = make_url(PG_URL).update_query_dict({"options": f"-csearch_path={schema}"})
        yield url.render_as_string(hide_password=False)
        with admin.begin() as conn:
            conn.exec_driver_sql(f'DROP SCHEMA "{schema}" CASCADE')
    finally:
        admin.dispose()


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    # the web watchdog's 2 s is tested where it is the subject (tolerant_settings below)
    # so is the control process's 0.5 s heartbeat watch (tests/runtime, injected clocks):
    # at load 13-17 a test's runtime supervisor was starved 0.5 s and the session faulted
    return Settings(
        data_dir=tmp_path / "data",
        database_url=database_url,
        web_timeout_s=10.0,
        heartbeat_timeout_s=5.0,
    )


@pytest.fixture
def app(settings: Settings) -> FastAPI:
    return create_app(settings)


@pytest.fixture
def client(app: FastAPI) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


@cache
def _hash(password: str) -> str:
    return hash_password(password)  # real argon2, computed once per password per run


def add_user(app: FastAPI, username: str, role: str, password: str = PASSWORD, active=True) -> int:
    with app.state.sessionmaker() as session:
        user = User(username=username, password_hash=_hash(password), role=role, active=active)
        session.add(user)
        session.commit()
        return user.id


def login(client: TestClient, username: str, password: str = PASSWORD) -> dict[str, str]:
    r = client.post("/api/v1/auth/token", data={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


@dataclass
class Actor:
    id: int
    username: str
    headers: dict[str, str]


@dataclass
class Team:
    admin: Actor
    alice: Actor  # therapist
    bob: Actor  # therapist


def token_headers(app: FastAPI, user_id: int) -> dict[str, str]:
    """A token as the login endpoint makes it, without paying argon2 for each test
    (logging in itself is tested in ``test_auth``)."""
    with app.state.sessionmaker() as session:
        user = session.get(User, user_id)
        assert user is not None
        token = create_access_token(user, app.state.settings)
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture
def team(client: TestClient, app: FastAPI) -> Team:
    actors = {}
    for name, role in (("admin", "admin"), ("alice", "therapist"), ("bob", "therapist")):
        uid = add_user(app, name, role)
        actors[name] = Actor(uid, name, token_headers(app, uid))
    return Team(**actors)


def patient_body(code: str = "P-001", **changes) -> dict:
    body = {
        "code": code,
        "height_m": 1.72,
        "mass_kg": 70.0,
        "arm_side": "right",
        "mas_level": 1,
        "rom_lower_deg": [-30.0, -20.0, -60.0, 5.0, -70.0, -20.0, -40.0],
        "rom_upper_deg": [100.0, 120.0, 60.0, 110.0, 70.0, 15.0, 50.0],
    }
    body.update(changes)
    return body


def new_session(client: TestClient, actor: Actor, exercises: list[dict] | None = None) -> int:
    """A new (idle) passive session of a new patient of ``actor``'s, through the API."""
    r = client.post("/api/v1/patients", json=patient_body(), headers=actor.headers)
    assert r.status_code == 201, r.text
    plan = exercises or [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}]
    body = {"patient_id": r.json()["id"], "mode": "passive", "exercises": plan}
    r = client.post("/api/v1/sessions", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def refused_code(client: TestClient, url: str) -> int:
    """The close code of a WebSocket at ``url`` that the server closes before any data."""
    with pytest.raises(WebSocketDisconnect) as info, client.websocket_connect(url) as ws:
        ws.receive_bytes()
    return int(info.value.code)


def tolerant_settings(tmp_path, database_url: str, **changes) -> Settings:
    """Settings whose deadline policy is the most tolerant the settings allow: for tests
    of real-time sessions whose subject is not the VM's scheduling (the policy itself is
    tested where it is the subject: tests/app/test_safety.py,
    tests/runtime/test_worker_policy.py; the real figures are `exorehab bench`'s)."""
    # the web watchdog too (the dashboard silent 2 s = a protective stop): here the
    # "web process" is the test process, and a loaded CI run saw its heartbeat thread
    # starved 2 s; the watch is tested where it is the subject (test_runtime_logic.py
    # on an injected clock, tests/runtime/test_crash.py with SIGSTOP)
    base = {
        "deadline_max_missed_per_s": 500,
        "deadline_max_gap_ms": 100.0,
        "web_timeout_s": 10.0,
        "heartbeat_timeout_s": 5.0,
    }
    return Settings(data_dir=tmp_path / "data", database_url=database_url, **{**base, **changes})
