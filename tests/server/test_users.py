"""User management by admins: create, list, change role, deactivate, and the guards."""

from __future__ import annotations

from .conftest import login

USERS = "/api/v1/users"


def test_an_admin_creates_a_therapist_who_can_log_in(client, team):
    r = client.post(
        USERS,
        json={"username": "dora", "password": "a long enough password"},
        headers=team.admin.headers,
    )
    assert r.status_code == 201
    body = r.json()
    assert body["role"] == "therapist" and body["active"] is True
    assert "password" not in body and "password_hash" not in body
    login(client, "dora", "a long enough password")
    names = [u["username"] for u in client.get(USERS, headers=team.admin.headers).json()["items"]]
    assert names == ["admin", "alice", "bob", "dora"]


def test_duplicate_username_is_409(client, team):
    r = client.post(
        USERS,
        json={"username": "alice", "password": "another long password"},
        headers=team.admin.headers,
    )
    assert r.status_code == 409 and "alice" in r.json()["detail"]


def test_short_password_and_bad_username_are_422_naming_the_field(client, team):
    r = client.post(
        USERS, json={"username": "erin", "password": "short"}, headers=team.admin.headers
    )
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "password"]
    assert "at least 12" in r.json()["detail"][0]["msg"]
    r = client.post(
        USERS,
        json={"username": "no spaces", "password": "a long enough password"},
        headers=team.admin.headers,
    )
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "username"]


def test_role_and_active_changes_are_applied_and_audited(client, team):
    r = client.patch(f"{USERS}/{team.bob.id}", json={"role": "admin"}, headers=team.admin.headers)
    assert r.status_code == 200 and r.json()["role"] == "admin"
    r = client.patch(f"{USERS}/{team.bob.id}", json={"active": False}, headers=team.admin.headers)
    assert r.status_code == 200 and r.json()["active"] is False
    audit = client.get("/api/v1/audit?action=user.update", headers=team.admin.headers).json()
    assert [e["detail"] for e in audit["items"]] == [
        {"active": [True, False]},
        {"role": ["therapist", "admin"]},
    ]


def test_an_admin_cannot_remove_themself_or_the_last_admin(client, team):
    me = f"{USERS}/{team.admin.id}"
    for change in ({"active": False}, {"role": "therapist"}):
        r = client.patch(me, json=change, headers=team.admin.headers)
        assert r.status_code == 409 and "yourself" in r.json()["detail"]
    # with a second admin, the first may be removed by the second, but not the other way
    client.patch(f"{USERS}/{team.bob.id}", json={"role": "admin"}, headers=team.admin.headers)
    r = client.patch(me, json={"active": False}, headers=team.bob.headers)
    assert r.status_code == 200
    r = client.patch(f"{USERS}/{team.bob.id}", json={"active": False}, headers=team.bob.headers)
    assert r.status_code == 409


def test_password_reset_by_an_admin(client, team):
    r = client.patch(
        f"{USERS}/{team.alice.id}",
        json={"password": "a brand new password"},
        headers=team.admin.headers,
    )
    assert r.status_code == 200
    login(client, "alice", "a brand new password")
    r = client.patch(f"{USERS}/{team.alice.id}", json={"role": None}, headers=team.admin.headers)
    assert r.status_code == 422 and "cannot be null" in r.text


def test_unknown_user_ids_are_404_and_absurd_ones_422(client, team):
    assert client.get(f"{USERS}/4242", headers=team.admin.headers).status_code == 404
    assert client.get(f"{USERS}/{2**40}", headers=team.admin.headers).status_code == 422
    assert client.get(f"{USERS}/abc", headers=team.admin.headers).status_code == 422
