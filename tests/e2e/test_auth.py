"""A browser without a login: every page is the login, no data, no socket.

The WebSockets are opened from the page itself (``new WebSocket`` in the browser), as
the viser client and the live view do: without a token, or with a bad one, the server
accepts and closes at once with 4401 (4404 for a session the user may not see),
before any data (``app.server.routers.sessions.refuse_socket``). A valid token on the
same URL opens and receives data: the refusals are not an unreachable URL.
"""

from __future__ import annotations

import re
import time
from typing import Any
from urllib.parse import parse_qs, urlsplit

import httpx
import pytest

from .conftest import Api, Tab, expect, login, open_live

pytestmark = pytest.mark.e2e

ROUTES = [
    "#/login",
    "#/patients",
    "#/patients/new",
    "#/patients/{pid}",
    "#/exercises",
    "#/sessions/new",
    "#/sessions/{sid}",
    "#/history",
    "#/history/{sid}",
]

OPEN_WS = """async ([url, protocols]) => await new Promise((resolve) => {
  const ws = protocols.length ? new WebSocket(url, protocols) : new WebSocket(url);
  ws.binaryType = "arraybuffer";
  const got = {opened: false, messages: 0, code: null, reason: null};
  ws.onopen = () => { got.opened = true; };
  ws.onmessage = () => { got.messages += 1; if (protocols.length || got.messages > 1) ws.close(); };
  ws.onclose = (e) => { got.code = e.code; got.reason = e.reason; resolve(got); };
  setTimeout(() => { got.timeout = true; ws.close(); resolve(got); }, 10000);
})"""


def _ws(tab: Tab, path: str, protocols: list[str] | None = None) -> dict[str, Any]:
    url = f"ws://{tab.server.host}{path}"
    return dict(tab.page.evaluate(OPEN_WS, [url, protocols or []]))


def _viser_protocol() -> list[str]:
    import viser

    return [f"viser-v{viser.__version__}"]


def test_every_page_without_login_shows_the_login_and_no_data(ui: Tab, api: Api) -> None:
    patient = api.patient()
    sid = api.session(patient["id"])
    api_answers: list[tuple[int, str]] = []
    ui.page.on(
        "response",
        lambda r: api_answers.append((r.status, r.url)) if "/api/v1/" in r.url else None,
    )
    page = ui.page
    for route in ROUTES:
        ui.goto(route.format(pid=patient["id"], sid=sid))
        expect(page).to_have_url(re.compile(r"#/login"))
        expect(page.get_by_label("Username", exact=True)).to_be_visible()
        expect(page.get_by_label("Password", exact=True)).to_be_visible()
        expect(page.get_by_role("button", name="Sign in", exact=True)).to_be_visible()
        expect(page.get_by_role("button", name="Sign out", exact=True)).to_be_hidden()
        expect(page.get_by_role("link", name="Patients", exact=True)).to_be_hidden()
        expect(page.locator("#session-state")).to_have_count(0)
        expect(page.locator("#viewer-box iframe")).to_have_count(0)
        assert patient["code"] not in page.content(), route
    data = [(s, u) for s, u in api_answers if 200 <= s < 300]
    assert not data, f"API data without a login: {data}"
    assert not ui.outside_urls(), ui.outside_urls()


def test_wrong_password_is_an_alert_and_signs_nobody_in(ui: Tab) -> None:
    page = ui.page
    ui.goto("#/login")
    page.get_by_label("Username", exact=True).fill("therapist-e2e")
    page.get_by_label("Password", exact=True).fill("not the password at all")
    page.get_by_role("button", name="Sign in", exact=True).click()
    alert = page.get_by_role("alert").filter(visible=True)
    expect(alert.first).to_be_visible()
    expect(alert.first).not_to_have_text("")
    expect(page.get_by_role("button", name="Sign out", exact=True)).to_be_hidden()
    assert page.evaluate("() => sessionStorage.length") == 0


@pytest.mark.parametrize("kind", ["viser", "stream"])
def test_sockets_without_a_valid_token_are_refused_before_any_data(
    ui: Tab, api: Api, kind: str
) -> None:
    sid = api.session(api.patient()["id"])
    ui.goto("/readyz")  # a page of the server's origin, signed out
    protocols = _viser_protocol() if kind == "viser" else []
    path = f"/api/v1/sessions/{sid}/{kind}"
    for query in ("", "?token=", "?token=not-a-token", "?token=" + api.token[:-4] + "AAAA"):
        got = _ws(ui, path + query, protocols)
        assert not got.get("timeout"), (query, got)
        assert got["messages"] == 0, (query, got)
        assert got["code"] == 4401, (query, got)
    # signed in, but no such session: 4404, no data
    got = _ws(ui, f"/api/v1/sessions/2147483647/{kind}?token={api.token}", protocols)
    assert got["messages"] == 0 and got["code"] == 4404, got
    # the control: the same URL with the therapist's token opens and sends data
    got = _ws(ui, f"{path}?token={api.token}", protocols)
    assert got["opened"] and got["messages"] >= 1, got
    assert not ui.outside_urls(), ui.outside_urls()


JWT_IN_STORAGE = """() => Object.keys(sessionStorage).some((k) =>
  /^[A-Za-z0-9_-]+\\.[A-Za-z0-9_-]+\\.[A-Za-z0-9_-]+$/.test(sessionStorage.getItem(k) || ""))"""


def test_signing_out_returns_to_the_login_and_forgets_the_token(ui: Tab) -> None:
    page = ui.page
    login(ui)
    assert page.evaluate(JWT_IN_STORAGE), "no bearer token kept in sessionStorage"
    # nothing but the language this browser shows before anyone signs in
    kept = page.evaluate("() => Object.fromEntries(Object.entries(localStorage))")
    assert kept == {"exorehab.language": "en"}, "data left in localStorage"
    token = page.evaluate("() => sessionStorage.getItem('exorehab.token')")
    me = f"{ui.server.api}/users/me"
    assert httpx.get(me, headers={"Authorization": f"Bearer {token}"}).status_code == 200
    page.get_by_role("button", name="Sign out", exact=True).click()
    expect(page).to_have_url(re.compile(r"#/login"))
    expect(page.get_by_label("Username", exact=True)).to_be_visible()
    assert not page.evaluate(JWT_IN_STORAGE), "the token outlived the sign-out"
    # signed out on the server too: the token is refused, not only forgotten
    r = httpx.get(me, headers={"Authorization": f"Bearer {token}"}, timeout=30)
    assert r.status_code == 401, r.text
    ui.goto("#/patients")
    expect(page).to_have_url(re.compile(r"#/login"))
    expect(page.get_by_role("button", name="Sign out", exact=True)).to_be_hidden()


def test_a_sign_out_elsewhere_sends_the_page_to_the_login_saying_why(ui: Tab, api: Api) -> None:
    """Signing out on another device (here: the API) revokes this page's token too; its
    next request answers 401 and the page shows the server's reason on the login."""
    page = ui.page
    login(ui)
    assert api.post("/auth/logout").status_code == 204
    ui.goto("#/history")
    expect(page).to_have_url(re.compile(r"#/login"))
    expect(page.get_by_role("alert")).to_have_text(
        "Signed out (a sign-out, a password or role change): sign in again."
    )
    login(ui)  # and signing in again works


def _payload(token: str) -> dict[str, Any]:
    import base64
    import json

    part = token.split(".")[1]
    return dict(json.loads(base64.urlsafe_b64decode(part + "=" * (-len(part) % 4))))


def test_a_page_in_use_refreshes_its_token_before_it_expires(ui: Tab) -> None:
    """On the page's own clock (Playwright's fake timers, the server's is real): the
    token (60 min) is exchanged a few minutes before it expires, not earlier, for a
    fresh one of the same user and version, kept where the old one was; the page stays
    signed in and the new token works."""
    page = ui.page
    page.clock.install()
    login(ui)  # its requests are the page's use since the token came
    old = page.evaluate("() => sessionStorage.getItem('exorehab.token')")
    page.clock.fast_forward("54:00")
    assert not [u for u in ui.urls if u.endswith("/auth/refresh")], "refreshed too early"
    with page.expect_response(lambda r: r.url.endswith("/api/v1/auth/refresh")) as answer:
        page.clock.fast_forward("02:00")  # 56 min: past the refresh time (5 min before)
    assert answer.value.status == 200
    # polled from here, bounded: the page's own timers (wait_for_function's polling
    # among them) run on the fake clock, which stands still; a loaded CI run's page
    # stored the token after the first check and the wait never looked again
    deadline = time.monotonic() + 30
    new = old
    while new == old and time.monotonic() < deadline:
        page.wait_for_timeout(100)
        new = page.evaluate("() => sessionStorage.getItem('exorehab.token')") or old
    assert new != old
    for claim in ("sub", "tv"):
        assert _payload(new)[claim] == _payload(old)[claim], claim
    expect(page.get_by_role("button", name="Sign out", exact=True)).to_be_visible()
    me = httpx.get(
        f"{ui.server.api}/users/me", headers={"Authorization": f"Bearer {new}"}, timeout=30
    )
    assert me.status_code == 200, me.text


def test_the_live_page_moves_its_stream_and_3d_view_to_the_refreshed_token(
    ui: Tab, api: Api
) -> None:
    """The stream and the 3D view carry the token they were opened with, which the
    server refuses once it expires: after a refresh the live page opens its stream
    with the new token and asks for a new view token, and stays on the session."""
    page = ui.page
    sid = api.session(api.patient()["id"])
    page.clock.install()
    login(ui)
    open_live(ui, sid)
    link = page.locator(".link-state")
    expect(link).to_contain_text("connected", timeout=30_000)

    def streams() -> list[str]:
        return [u for u in ui.urls if f"/sessions/{sid}/stream" in u]

    def views() -> int:
        return len([u for u in ui.urls if u.endswith("/view-token")])

    deadline = time.monotonic() + 30  # the 3D view asks for its token on its own time
    while views() < 1 and time.monotonic() < deadline:
        page.wait_for_timeout(100)
    before_views = views()
    assert len(streams()) == 1 and before_views >= 1, (streams(), before_views)
    with page.expect_response(lambda r: r.url.endswith("/api/v1/auth/refresh")) as answer:
        page.clock.fast_forward("56:00")
    assert answer.value.status == 200
    new = answer.value.json()["access_token"]
    deadline = time.monotonic() + 30
    while (len(streams()) < 2 or views() <= before_views) and time.monotonic() < deadline:
        page.wait_for_timeout(100)
    assert len(streams()) == 2, streams()
    assert parse_qs(urlsplit(streams()[1]).query)["token"] == [new]
    assert views() > before_views  # a new view token for the 3D view
    expect(link).to_contain_text("connected", timeout=30_000)
    assert page.url.endswith(f"#/sessions/{sid}")  # not sent to the login
