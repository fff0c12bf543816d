"""User management by admins: create, list, change role, deactivate, and the guards."""

from __future__ import annotations

import pytest

from .conftest import PASSWORD, login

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
        {"active": [True, False], "tokens": "revoked"},
        {"role": ["therapist", "admin"], "tokens": "revoked"},
    ]


def test_an_admin_cannot_remove_themself_or_the_last_admin(client, team):
    me = f"{USERS}/{team.admin.id}"
    for change in ({"active": False}, {"role": "therapist"}):
        r = client.patch(me, json=change, headers=team.admin.headers)
        assert r.status_code == 409 and "yourself" in r.json()["detail"]
    # with a second admin, the first may be removed by the second, but not the other way
    client.patch(f"{USERS}/{team.bob.id}", json={"role": "admin"}, headers=team.admin.headers)
    bob = login(client, "bob")  # the promotion revoked bob's earlier tokens
    r = client.patch(me, json={"active": False}, headers=bob)
    assert r.status_code == 200
    r = client.patch(f"{USERS}/{team.bob.id}", json={"active": False}, headers=bob)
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


def test_a_name_differing_only_by_case_is_taken(client, team):
    for name in ("ALICE", "Alice", "aLiCe"):
        r = client.post(
            USERS, json={"username": name, "password": PASSWORD}, headers=team.admin.headers
        )
        assert r.status_code == 409, name
        assert r.json()["detail"] == f"username {name!r} is taken (names ignore case)"
    total = client.get(USERS, headers=team.admin.headers).json()["total"]
    assert total == 3


GUESSABLE = [
    ("aaaaaaaaaaaa", "repeats"),  # long enough, but one character
    ("password1234", "very common password"),
    ("qwertyuiop12", "commonly used password"),
    ("dorakowalska1", "common pattern"),  # the username and a digit
]


@pytest.mark.parametrize(("password", "why"), GUESSABLE)
def test_guessable_passwords_are_422_saying_what_to_do(client, team, password, why):
    """At creation, at an admin's reset and at one's own change alike."""
    attempts = [
        ("post", USERS, {"username": "dorakowalska", "password": password}, "password"),
        ("patch", f"{USERS}/{team.alice.id}", {"password": password}, "password"),
    ]
    for method, url, body, field in attempts:
        if "dorakowalska" in password and method == "patch":
            continue  # alice's name is not in it
        r = client.request(method, url, json=body, headers=team.admin.headers)
        assert r.status_code == 422, (method, r.text)
        [err] = r.json()["detail"]
        assert err["loc"] == ["body", field]
        assert err["msg"].startswith("password is too easy to guess (")
        assert why in err["msg"] and "four or more unrelated words" in err["msg"]
    if "dorakowalska" not in password:
        body = {"current_password": PASSWORD, "new_password": password}
        r = client.post(f"{USERS}/me/password", json=body, headers=team.bob.headers)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "new_password"]
    assert client.get(f"{USERS}/me", headers=team.alice.headers).status_code == 200  # unchanged


def test_a_name_based_password_is_guessable_for_its_user_only(client, team):
    body = {"username": "dorakowalska", "password": "dorakowalska1"}
    assert client.post(USERS, json=body, headers=team.admin.headers).status_code == 422
    body = {"username": "erin", "password": "dorakowalska1"}
    assert client.post(USERS, json=body, headers=team.admin.headers).status_code == 201


def test_one_changes_their_own_password(client, team, app):
    bob = team.bob
    url = f"{USERS}/me/password"
    wrong = {"current_password": "not bob's password at all", "new_password": "a fresh one"}
    r = client.post(url, json=wrong, headers=bob.headers)
    assert r.status_code == 403 and r.json()["detail"] == "the current password is wrong"
    new = "violet kettles hum at dusk"
    r = client.post(
        url, json={"current_password": PASSWORD, "new_password": new}, headers=bob.headers
    )
    assert r.status_code == 200, r.text
    mine = {"Authorization": f"Bearer {r.json()['access_token']}"}
    assert client.get(f"{USERS}/me", headers=mine).status_code == 200  # this device stays in
    assert client.get(f"{USERS}/me", headers=bob.headers).status_code == 401  # others are out
    login(client, "bob", new)
    actions = [
        (e["action"], e["detail"])
        for e in client.get("/api/v1/audit", headers=team.admin.headers).json()["items"]
        if e["action"].startswith("user.password")
    ]
    assert sorted(actions) == [
        ("user.password", {"tokens": "revoked"}),
        ("user.password_failed", {"address": "testclient"}),  # the client address
    ]
    assert PASSWORD not in repr(actions) and new not in repr(actions)


def test_each_user_chooses_the_dashboards_language_and_it_is_kept(client, team):
    me = client.get(f"{USERS}/me", headers=team.alice.headers).json()
    assert me["language"] is None  # the clinic's until chosen
    clinic = client.get("/api/v1/clinic", headers=team.alice.headers).json()
    assert clinic["language"] == "en" and clinic["languages"] == ["en", "fr"]
    r = client.patch(f"{USERS}/me", json={"language": "fr"}, headers=team.alice.headers)
    assert r.status_code == 200 and r.json()["language"] == "fr"
    assert client.get(f"{USERS}/me", headers=team.alice.headers).json()["language"] == "fr"
    # one user's choice is theirs alone
    assert client.get(f"{USERS}/me", headers=team.bob.headers).json()["language"] is None
    entries = client.get("/api/v1/audit", headers=team.admin.headers).json()["items"]
    assert any(
        e["action"] == "user.update" and e["detail"] == {"language": [None, "fr"]} for e in entries
    )
    for bad in ({"language": "de"}, {"language": "fr", "role": "admin"}, {}):
        r = client.patch(f"{USERS}/me", json=bad, headers=team.alice.headers)
        assert r.status_code == 422, bad
    assert client.get(f"{USERS}/me", headers=team.alice.headers).json()["language"] == "fr"
    r = client.patch(f"{USERS}/me", json={"language": None}, headers=team.alice.headers)
    assert r.json()["language"] is None


def test_an_admin_sets_a_new_accounts_language(client, team):
    body = {"username": "elise", "password": "a long enough password", "language": "fr"}
    r = client.post(USERS, json=body, headers=team.admin.headers)
    assert r.status_code == 201 and r.json()["language"] == "fr"
    uid = r.json()["id"]
    r = client.patch(f"{USERS}/{uid}", json={"language": "en"}, headers=team.admin.headers)
    assert r.json()["language"] == "en"
    r = client.patch(f"{USERS}/{uid}", json={"language": None}, headers=team.admin.headers)
    assert r.json()["language"] is None
    r = client.patch(f"{USERS}/{uid}", json={"role": None}, headers=team.admin.headers)
    assert r.status_code == 422  # only the language may be cleared
