"""Issue 13's polish items, each a check of the page's layout or DOM in Chromium, at
the desktop size (1280×800) and at tablet width (820×1180, an iPad Air held upright):

- the live view shows all seven joints' tracking errors without scrolling;
- its state badge is styled when a running session's page is opened afresh;
- Escape in the re-arm dialog closes the dialog (and presses nothing); Escape
  elsewhere on the live page still presses STOP;
- "The session has ended" does not sit beside Re-arm;
- the session form's drop-downs show their whole text, and its plan says "speed";
- the patient list's codes and the exercise table fit at tablet width;
- plot ticks never read "-0.0" or "1e-4°"; the exercise page's legend is not clipped.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

from .conftest import (
    DESKTOP,
    Api,
    Tab,
    box,
    expect,
    live_running,
    state,
    wait_streaming,
)

if TYPE_CHECKING:

    from playwright.sync_api import FloatRect

pytestmark = pytest.mark.e2e

TABLET_WIDE = (820, 1180)
JOINTS = 7


def _inside(b: FloatRect | None, width: int, height: int) -> bool:
    return (
        b is not None
        and b["x"] >= -0.5
        and b["y"] >= -0.5
        and b["x"] + b["width"] <= width + 0.5
        and b["y"] + b["height"] <= height + 0.5
    )


def test_desktop_live_view_shows_all_seven_error_plots_without_scrolling(ui: Tab, api: Api) -> None:
    page = ui.page
    live_running(ui, api)
    wait_streaming(ui)
    page.evaluate("() => window.scrollTo(0, 0)")
    plots = page.locator("#error-plots .plot-err")
    expect(plots).to_have_count(JOINTS)
    width, height = DESKTOP
    boxes = [plots.nth(j).bounding_box() for j in range(JOINTS)]
    ui.screenshot("polish-live-1280x800")
    outside = [(j + 1, b) for j, b in enumerate(boxes) if not _inside(b, width, height)]
    assert not outside, f"error plots not fully in the 1280×800 viewport: {outside}"
    # each is a real plot (its canvas drawn at a readable size), not a squashed box
    for j in range(JOINTS):
        canvas = plots.nth(j).locator("canvas").bounding_box()
        assert canvas is not None and canvas["height"] >= 60 and canvas["width"] >= 200, (j, canvas)


def _press_stop_and_see_stopped(tab: Tab) -> None:
    tab.page.locator("#estop").click()
    expect(state(tab)).to_have_text("stopped")


def test_the_state_badge_is_styled_when_a_running_session_is_reopened(ui: Tab, api: Api) -> None:
    page = ui.page
    live_running(ui, api)
    page.reload()  # the page opened afresh on a session already running
    badge = page.locator("#session-state")
    expect(badge).to_have_text("running", timeout=60_000)
    expect(badge).to_have_attribute("data-state", "running")
    # the running style (app.css .state[data-state="running"]), not the grey default
    expect(badge).to_have_css("background-color", "rgb(22, 163, 74)")
    expect(badge).to_have_css("color", "rgb(255, 255, 255)")


def _estop_requests(tab: Tab) -> int:
    return sum(1 for u in tab.urls if "/estop" in u and "healthz" not in u)


def test_escape_in_the_rearm_dialog_closes_it_and_stops_nothing(ui: Tab, api: Api) -> None:
    page = ui.page
    live_running(ui, api)
    _press_stop_and_see_stopped(ui)
    note = page.locator(".done-note")
    rearm = page.get_by_role("button", name="Re-arm", exact=True)
    expect(rearm).to_be_visible()
    expect(note).to_be_visible()
    # the note is on its own line under the actions, and does not say "ended" beside
    # the Re-arm that can run the session again
    assert box(ui, ".done-note")["y"] >= box(ui, ".controls")["y"] + box(ui, ".controls")["height"]
    expect(note).not_to_contain_text("has ended")
    expect(note).to_contain_text("re-arm")

    rearm.click()
    dialog = page.locator("dialog.rearm-dialog")
    expect(dialog).to_be_visible()
    stops = _estop_requests(ui)
    page.keyboard.press("Escape")
    expect(dialog).to_be_hidden()
    assert page.evaluate("() => document.querySelector('dialog.rearm-dialog').open") is False
    expect(rearm).to_be_focused()  # back where the user was
    page.wait_for_timeout(300)  # a stop, had one been sent, would be on its way
    assert _estop_requests(ui) == stops, "Escape in the re-arm dialog pressed STOP"
    expect(state(ui)).to_have_text("stopped")

    # Escape elsewhere on the live page keeps its role: re-arm, start, Escape stops
    rearm.click()
    page.get_by_role("button", name="Confirm", exact=True).click()
    expect(state(ui)).to_have_text("armed")
    page.get_by_role("button", name="Start", exact=True).click()
    expect(state(ui)).to_have_text("running", timeout=90_000)
    page.locator("h1").click()  # focus on the page, not on a control
    page.keyboard.press("Escape")
    expect(state(ui)).to_have_text("stopped")
    assert _estop_requests(ui) > stops


def test_the_live_plan_says_speed(ui: Tab, api: Api) -> None:
    live_running(ui, api)
    plan = ui.page.locator(".plan-text")
    expect(plan).to_contain_text("× 100 at speed 1")
    assert " at 1," not in (plan.text_content() or "") + ","
