"""The patient screen in a real browser: opened from the live view's "Patient screen"
button into a window of its own, signed in with the session's viewing token only (no
login in its storage), it follows a fast-clock session — the repetition count climbs,
"Well done — keep going" while the arm tracks, "Rest now" in a pause, "The therapist
has stopped the session" after Stop — with nothing on it to click and no
Content-Security-Policy violation; a refused token gets a calm sentence. Saves the
README's picture of it (``EXOREHAB_UPDATE_SCREENSHOTS=1``). Waits are Playwright
timeouts (bounded)."""

from __future__ import annotations

import base64
import json
import re
from typing import TYPE_CHECKING, Any

import pytest

from .conftest import ARTIFACTS, Api, Tab, expect, live_running, readme_image
from .test_csp import _watch as watch_csp

if TYPE_CHECKING:
    from playwright.sync_api import Page

pytestmark = pytest.mark.e2e

CLICKABLE = (
    "a, button, input, select, textarea, summary, label, [tabindex], [contenteditable],"
    " [onclick], [role=button], [role=link], [role=checkbox], [role=slider]"
)
KEY = "exorehab.patient-screen"  # its sessionStorage: {session, token}
CLOSED = "This screen has closed. Your therapist can open it again."


def _claims(token: str) -> dict[str, Any]:
    """A JWT's payload (not verified: the server did)."""
    part = token.split(".")[1]
    return dict(json.loads(base64.urlsafe_b64decode(part + "=" * (-len(part) % 4))))


def _count(patient: Page) -> int:
    text = patient.locator("#ps-count").inner_text()
    m = re.fullmatch(r"(\d+) of 100", text)
    assert m is not None, text
    return int(m.group(1))


def _climbs(patient: Page, n: int) -> None:
    """Wait for the repetition count to pass ``n``."""
    patient.wait_for_function(
        "(n) => parseInt(document.getElementById('ps-count').textContent, 10) > n", arg=n
    )


def test_the_patient_screen_follows_the_session(ui: Tab, api: Api) -> None:
    page = ui.page
    violations, csp_console = watch_csp(ui)  # every page of the context: the window too
    sid = live_running(ui, api)
    with ui.context.expect_page() as opened:
        page.get_by_role("button", name="Patient screen", exact=True).click()
    patient = opened.value
    errors: list[str] = []
    patient.on("pageerror", lambda e: errors.append(str(e)))
    patient.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    expect(page.locator(".patient-screen-note")).to_contain_text("Opened in a new window")
    words = patient.locator("#ps-words")
    expect(words).to_have_text("Well done — keep going")
    # the view token came in the fragment and left the address bar; no login here
    # (the language of the live view stays: the screen speaks it, after a reload too)
    assert patient.url.endswith(f"/patient.html#session={sid}&lang=en"), patient.url
    keys = patient.evaluate("() => Object.keys(sessionStorage)")
    assert keys == [KEY], keys
    assert patient.evaluate("() => window.opener") is None
    kept = patient.evaluate(f"() => JSON.parse(sessionStorage.getItem({KEY!r}))")
    assert kept["session"] == sid
    claims = _claims(kept["token"])  # the session's viewing token, not a login
    assert (claims["scope"], claims["target"]) == ("view", f"sessions/{sid}"), claims

    # the count climbs with the session (repetitions of 100)
    expect(patient.locator("#ps-count")).to_have_text(re.compile(r"^\d+ of 100$"))
    first = _count(patient)
    _climbs(patient, first)
    # the live view refreshes its login: the screen gets a fresh viewing token and
    # carries on with it (its first one would expire with the login)
    page.evaluate("() => document.dispatchEvent(new CustomEvent('exorehab:token'))")
    patient.wait_for_function(
        f"(old) => JSON.parse(sessionStorage.getItem({KEY!r})).token !== old", arg=kept["token"]
    )
    fresh = patient.evaluate(f"() => JSON.parse(sessionStorage.getItem({KEY!r})).token")
    assert _claims(fresh)["target"] == f"sessions/{sid}" and _claims(fresh)["jti"] != claims["jti"]
    now = _count(patient)
    _climbs(patient, now)
    expect(patient.locator("#ps-task")).to_have_text("Follow the circle with your elbow")
    expect(patient.locator("#ps-picture")).to_be_visible()
    expect(patient.locator("#ps-picture.on-target")).to_have_count(1)
    # nothing to click, nothing to type into, nothing to tab to
    assert patient.locator(CLICKABLE).count() == 0
    patient.keyboard.press("Tab")
    assert patient.evaluate("() => document.activeElement === document.body")

    shot = ARTIFACTS / f"{ui.name}-patient-screen.png"
    patient.screenshot(path=str(shot))
    readme_image(shot, "patient-screen.png")

    api.ok("POST", f"/sessions/{sid}/pause")
    expect(words).to_have_text("Rest now")
    expect(patient.locator("body")).to_have_attribute("data-state", "paused")
    api.ok("POST", f"/sessions/{sid}/resume")
    expect(words).to_have_text("Well done — keep going")
    page.get_by_role("button", name="Stop", exact=True).click()
    expect(words).to_have_text("The therapist has stopped the session")
    expect(patient.locator("#ps-task")).to_have_text("")
    assert not errors, errors
    assert patient.evaluate("() => typeof window.__exorehabCsp") == "function"  # watched
    assert not violations and not csp_console, (violations, csp_console)


@pytest.mark.parametrize(
    "fragment", ["#session=1&token=not-a-token", "", "#session=1"], ids=["refused", "none", "kept"]
)
def test_a_refused_or_missing_token_gets_a_calm_sentence(ui: Tab, fragment: str) -> None:
    ui.goto(f"/patient.html{fragment}")
    expect(ui.page.locator("#ps-words")).to_have_text(CLOSED)
    expect(ui.page.locator("#ps-picture")).to_be_hidden()
    expect(ui.page.locator(".ps-count-box")).to_be_hidden()
    assert not ui.page_errors, ui.page_errors
