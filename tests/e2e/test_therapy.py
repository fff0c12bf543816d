"""The therapy panel of the live view (static/js/therapy.js) in a real browser.

- An assistive session's assistance, changed live: the "Assistance" control (− / slider
  / +) sends the change, the level in force is shown in words, the change is listed in
  the session's events with who made it, and the record's plots mark it (a dashed blue
  line, plots.js).
- A rest between repetitions: the live view says "Rest" while the arm holds still.

``fast`` clock; every wait is bounded."""

from __future__ import annotations

import pytest

from .conftest import REPETITIONS, START_S, USERNAME, Api, Tab, expect, login, open_live, start

pytestmark = pytest.mark.e2e

PLOTS = 8  # the 7 joints' error plots and the torques


def test_the_assistance_changes_live_and_is_marked(ui: Tab, api: Api) -> None:
    pid = api.patient()["id"]
    body = {
        "patient_id": pid,
        "mode": "assistive",
        "assistance": 0.5,
        "exercises": [{"exercise_id": "elbow-flexion", "repetitions": REPETITIONS}],
        "clock": "fast",
    }
    sid = int(api.ok("POST", "/sessions", json=body)["id"])
    api.started.append(sid)  # e-stopped at the end, whatever happens
    page = ui.page
    login(ui)
    open_live(ui, sid)
    value = page.locator("#assist-value")
    expect(value).to_have_text("50 %")
    more = page.get_by_role("button", name="More assistance", exact=True)
    expect(more).to_be_disabled()  # not live yet: nothing to change
    start(ui)
    more.click()
    expect(value).to_have_text("55 %")
    change = f"Assistance changed by {USERNAME}: 50 % → 55 %"
    events = page.locator("#session-events li")
    expect(events.filter(has_text=change)).to_have_count(1)
    # and marked on the live plots while it is in their 10 s window (the timeline is
    # fetched again as soon as the change is confirmed)
    page.wait_for_function(
        """() => [...document.querySelectorAll("#error-plots .uplot, #torque-plot .uplot")]
            .some((u) => Number(u.dataset.assistanceMarkers || 0) >= 1)"""
    )
    assert api.ok("GET", f"/sessions/{sid}")["assistance"] == 0.55  # the server's too
    page.get_by_role("button", name="Stop", exact=True).click()
    expect(page.locator("#session-state")).to_have_text("stopped")
    ui.goto(f"#/history/{sid}")
    expect(page.locator("ol.timeline li").filter(has_text=change)).to_have_count(1)
    page.wait_for_function(
        """(plots) => {
            const plotted = ".record-plots .uplot, .plot-torque .uplot";
            const shown = [...document.querySelectorAll(plotted)]
                .map((u) => Number(u.dataset.assistanceMarkers || 0));
            return shown.length === plots && shown.every((k) => k >= 1);
        }""",
        arg=PLOTS,
    )
    ui.screenshot("assistance-record")


def test_the_live_view_says_rest_between_repetitions(ui: Tab, api: Api) -> None:
    pid = api.patient()["id"]
    body = {
        "patient_id": pid,
        "mode": "passive",
        "exercises": [{"exercise_id": "elbow-flexion", "repetitions": 3, "rest_s": 60}],
        "clock": "fast",
    }
    sid = int(api.ok("POST", "/sessions", json=body)["id"])
    api.started.append(sid)
    page = ui.page
    login(ui)
    open_live(ui, sid)
    expect(page.locator(".plan-text")).to_contain_text("60 s rest between")
    start(ui)
    note = page.locator("#rest-note")
    # after the first repetition (≈ 15 s of session time); then a minute of rest
    expect(note).to_contain_text("the arm holds still at the start", timeout=START_S * 1000)
    expect(note).to_contain_text("Rest — ")
    expect(note).to_be_visible()
    ui.screenshot("live-rest")
    assert api.ok("GET", f"/sessions/{sid}")["repetitions_done"] >= 1  # one done before it
