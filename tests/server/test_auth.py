"""Authentication and roles: tokens, their expiry, 401s, 403s, and the login audit."""

from __future__ import annotations

from datetime import timedelta

import jwt
import pytest
from sqlalchemy import select

from app.server.models import AuditEntry, User, utcnow
from app.server.security import create_access_token

from .conftest import PASSWORD, add_user, login

TOKEN = "/api/v1/auth/token"
ADMIN_ONLY = [
    ("GET", "/api/v1/users"),
    ("POST", "/api/v1/users"),
    ("GET", "/api/v1/users/1"),
    ("PATCH", "/api/v1/users/1"),
    ("GET", "/api/v1/audit"),
]


def _bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def test_login_gives_a_bearer_token_for_the_user(client, app, settings):
    uid = add_user(app, "carol", "therapist")
    r = client.post(TOKEN, data={"username": "carol", "password": PASSWORD})
    assert r.status_code == 200
    body = r.json()
    assert body["token_type"] == "bearer"
    claims = jwt.decode(body["access_token"], settings.secret, algorithms=["HS256"])
    assert claims["sub"] == str(uid) and claims["role"] == "therapist"
    assert claims["exp"] - claims["iat"] == settings.token_minutes * 60
    me = client.get("/api/v1/users/me", headers=_bearer(body["access_token"]))
    assert me.status_code == 200 and me.json()["username"] == "carol"


@pytest.mark.parametrize(
    ("username", "password"),
    [("carol", "wrong password, long"), ("nobody", PASSWORD), ("carol\x00", PASSWORD)],
)
def test_bad_credentials_are_401_with_one_message(client, app, username, password):
    add_user(app, "carol", "therapist")
    r = client.post(TOKEN, data={"username": username, "password": password})
    assert r.status_code == 401
    assert r.json()["detail"] == "incorrect username or password"
    assert r.headers["www-authenticate"] == "Bearer"


@pytest.mark.parametrize("missing", ["username", "password"])
def test_an_empty_form_field_is_422_naming_it(client, app, missing):
    data = {"username": "carol", "password": PASSWORD, missing: ""}
    r = client.post(TOKEN, data=data)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", missing]


def test_no_token_is_401(client):
    for path in ("/api/v1/users/me", "/api/v1/patients", "/api/v1/audit"):
        r = client.get(path)
        assert r.status_code == 401, path
        assert r.headers["www-authenticate"] == "Bearer"


def test_expired_token_is_401(client, app, settings):
    uid = add_user(app, "carol", "therapist")
    with app.state.sessionmaker() as s:
        user = s.get(User, uid)
        old = create_access_token(user, settings, now=utcnow() - timedelta(hours=2), minutes=60)
        fresh = create_access_token(user, settings)
    r = client.get("/api/v1/users/me", headers=_bearer(old))
    assert r.status_code == 401 and "expired" in r.json()["detail"]
    assert client.get("/api/v1/users/me", headers=_bearer(fresh)).status_code == 200


def test_forged_or_malformed_tokens_are_401(client, app, settings):
    uid = add_user(app, "carol", "therapist")
    claims = {"sub": str(uid), "role": "admin", "iat": utcnow(), "exp": utcnow() + timedelta(1)}
    forged = jwt.encode(claims, "another key that is long enough to be used", algorithm="HS256")
    unsigned = jwt.encode(claims, None, algorithm="none")
    no_exp = jwt.encode({"sub": str(uid), "iat": utcnow()}, settings.secret, algorithm="HS256")
    huge_sub = jwt.encode({**claims, "sub": "9" * 40}, settings.secret, algorithm="HS256")
    for token in (forged, unsigned, no_exp, huge_sub, "not-a-jwt"):
        assert client.get("/api/v1/users/me", headers=_bearer(token)).status_code == 401


def test_a_deactivated_user_is_locked_out_at_once(client, team):
    assert client.get("/api/v1/patients", headers=team.alice.headers).status_code == 200
    r = client.patch(
        f"/api/v1/users/{team.alice.id}", json={"active": False}, headers=team.admin.headers
    )
    assert r.status_code == 200 and r.json()["active"] is False
    assert client.get("/api/v1/patients", headers=team.alice.headers).status_code == 401
    r = client.post(TOKEN, data={"username": "alice", "password": PASSWORD})
    assert r.status_code == 401


@pytest.mark.parametrize(("method", "path"), ADMIN_ONLY)
def test_admin_endpoints_are_403_for_therapists(client, team, method, path):
    r = client.request(method, path, headers=team.alice.headers, json={})
    assert r.status_code == 403
    assert "admin" in r.json()["detail"]
    r = client.request(method, path, headers=team.admin.headers, json={})
    assert r.status_code != 403  # the same call as an admin gets past the role check


def test_a_demoted_admin_loses_admin_access_with_the_same_token(client, team, app):
    second = add_user(app, "root2", "admin")
    headers = login(client, "root2")
    assert client.get("/api/v1/audit", headers=headers).status_code == 200
    r = client.patch(
        f"/api/v1/users/{second}", json={"role": "therapist"}, headers=team.admin.headers
    )
    assert r.status_code == 200
    assert client.get("/api/v1/audit", headers=headers).status_code == 403


def test_logins_are_audited_and_passwords_never_are(client, app):
    uid = add_user(app, "carol", "therapist")
    client.post(TOKEN, data={"username": "carol", "password": PASSWORD})
    client.post(TOKEN, data={"username": "carol", "password": "a wrong password!"})
    client.post(TOKEN, data={"username": "mallory", "password": "guessing a password"})
    with app.state.sessionmaker() as s:
        rows = s.scalars(select(AuditEntry).order_by(AuditEntry.id)).all()
    got = [(e.action, e.user_id, e.target, (e.detail or {}).get("reason")) for e in rows]
    assert got == [
        ("auth.login", uid, f"user:{uid}", None),
        ("auth.login_failed", uid, f"user:{uid}", "wrong password"),
        ("auth.login_failed", None, None, "unknown user"),
    ]
    assert rows[2].detail == {
        "username": "mallory",
        "reason": "unknown user",
        "address": "testclient",  # the client address (sign-in throttling, test_throttle)
    }
    text = repr([(e.action, e.target, e.detail) for e in rows])
    for secret in (PASSWORD, "a wrong password!", "guessing a password"):
        assert secret not in text
