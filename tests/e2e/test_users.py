"""The admins' user management page (``#/users``): list, create, change a role,
deactivate, reset a password, each checked against the API afterwards; a therapist
sees no link to it, is told the page is for administrators, and the API refuses them."""

from __future__ import annotations

import subprocess
import sys

import httpx
import pytest

from .conftest import CLIENT_LIMITS, ROOT, USERNAME, Api, Server, Tab, _env, expect, login, new_code

pytestmark = pytest.mark.e2e

ADMIN = "admin-e2e"
ADMIN_PASSWORD = "a long enough administrator password"


@pytest.fixture(scope="module")
def admin(server: Server) -> str:
    made = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.cli",
            "admin",
            "create",
            "--username",
            ADMIN,
            "--role",
            "admin",
            "--password-stdin",
        ],
        input=ADMIN_PASSWORD.encode() + b"\n",
        env=_env(server.data_dir),
        capture_output=True,
        timeout=60,
        cwd=ROOT,
    )
    # made once per server: another module (test_language_exercises) may have made it
    assert made.returncode == 0 or b"exists already" in made.stderr, made.stderr.decode()
    return ADMIN


def _token(server: Server, username: str, password: str) -> httpx.Response:
    return httpx.post(
        f"{server.api}/auth/token", data={"username": username, "password": password}, timeout=30
    )


def _as_admin(server: Server) -> httpx.Client:
    r = _token(server, ADMIN, ADMIN_PASSWORD)
    assert r.status_code == 200, r.text
    headers = {"Authorization": f"Bearer {r.json()['access_token']}"}
    return httpx.Client(base_url=server.api, headers=headers, timeout=30, limits=CLIENT_LIMITS)


def _user(client: httpx.Client, username: str) -> dict:
    items = client.get("/users", params={"limit": 500}).json()["items"]
    return next(u for u in items if u["username"] == username)


def test_a_therapist_has_no_users_page_and_the_api_refuses_them(ui: Tab, api: Api, admin: str):
    page = ui.page
    login(ui)
    expect(page.get_by_role("link", name="Patients", exact=True)).to_be_visible()
    expect(page.get_by_role("link", name="Users", exact=True)).to_have_count(0)
    assert page.locator("#nav-users").is_hidden()
    ui.goto("#/users")
    expect(page.get_by_role("alert")).to_have_text("Only administrators manage users.")
    expect(page.locator("table.users")).to_have_count(0)
    assert api.get("/users").status_code == 403
    assert api.post("/users", json={"username": "x-y-z", "password": "p" * 20}).status_code == 403


def test_an_admin_lists_creates_changes_deactivates_and_resets(ui: Tab, server: Server, admin: str):
    page = ui.page
    login(ui, ADMIN, ADMIN_PASSWORD)
    link = page.get_by_role("link", name="Users", exact=True)
    expect(link).to_be_visible()
    link.click()
    expect(page.locator("h1")).to_have_text("Users")
    table = page.locator("table.users")
    expect(table.locator(f'tr[data-user="{USERNAME}"]')).to_be_visible()
    expect(table.locator(f'tr[data-user="{ADMIN}"] th')).to_contain_text("(you)")

    name = new_code("nurse").lower()
    first = "a first long enough password"
    page.get_by_label("Username", exact=True).fill(name)
    page.get_by_label("Password", exact=True).fill(first)
    page.get_by_role("button", name="Create user", exact=True).click()
    row = table.locator(f'tr[data-user="{name}"]')
    expect(row).to_be_visible()
    expect(page.locator(".saved")).to_have_text(f"User {name} created.")
    with _as_admin(server) as client:
        assert _user(client, name)["role"] == "therapist"
        assert _token(server, name, first).status_code == 200

        row.get_by_label(f"Role of {name}").select_option("admin")
        expect(page.locator(".saved")).to_contain_text(f"{name} is now an administrator")
        assert _user(client, name)["role"] == "admin"

        table.locator(f'tr[data-user="{name}"]').get_by_role(
            "button", name=f"Deactivate {name}"
        ).click()
        expect(table.locator(f'tr[data-user="{name}"]')).to_contain_text("Deactivated")
        assert _user(client, name)["active"] is False
        assert _token(server, name, first).status_code != 200

        table.locator(f'tr[data-user="{name}"]').get_by_role(
            "button", name=f"Reactivate {name}"
        ).click()
        expect(table.locator(f'tr[data-user="{name}"]')).to_contain_text("Active")
        assert _user(client, name)["active"] is True

        second = "another long enough password"
        table.locator(f'tr[data-user="{name}"]').get_by_role(
            "button", name=f"Reset the password of {name}"
        ).click()
        page.get_by_label(f"New password for {name}", exact=True).fill(second)
        page.get_by_role("button", name="Set password", exact=True).click()
        expect(page.locator(".saved")).to_contain_text(f"Password of {name} reset")
        assert _token(server, name, second).status_code == 200
        assert _token(server, name, first).status_code != 200

    # the server's refusal is shown beside the row: an admin cannot deactivate themself
    table.locator(f'tr[data-user="{ADMIN}"]').get_by_role(
        "button", name=f"Deactivate {ADMIN}"
    ).click()
    expect(table.locator(f'tr[data-user="{ADMIN}"] .field-error')).to_contain_text(
        "cannot deactivate or demote yourself"
    )
