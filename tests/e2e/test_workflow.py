"""The clinical workflow in a real browser, one step after another, each through the
dashboard as a therapist does it:

1. an active range-of-motion assessment of the elbow with the robot; the therapist
   edits the proposal (a cautious 90° where the patient reached more) and accepts it;
2. the library's elbow flexion (10°–100°) then does not fit the patient: the exercise
   page says so, and its "Make a copy that fits this patient" saves a copy scaled into
   the accepted range, which fits;
3. an assistive session of that fitted copy, planned on the new-session form, run on
   the simulated arm, its assistance raised live (listed in its events);
4. the record: notes and pain before and after;
5. the progress page lists the session with its assistance, its repetitions, its
   participation and the pain scores.

Simulated arm on the ``fast`` clock; every wait is a Playwright timeout (bounded)."""

from __future__ import annotations

import re
import time
from typing import Any

import pytest

from .conftest import START_S, USERNAME, Api, Tab, choose, expect, login, new_code, start

pytestmark = pytest.mark.e2e

CAUTIOUS_UPPER = 90.0  # [deg] the elbow's upper limit the therapist accepts
MOVED = 0.3  # the share of the movement done before the therapist stops


def _moves(api: Api, sid: int, timeout_s: float = 120.0) -> None:
    """Wait (bounded) until the session has done ``MOVED`` of its movement."""
    deadline = time.monotonic() + timeout_s
    s: dict[str, Any] = {}
    while time.monotonic() < deadline:
        s = api.ok("GET", f"/sessions/{sid}")
        if s["progress"] >= MOVED:
            return
        time.sleep(0.25)
    raise AssertionError(f"session {sid} did not move: {s}")


def test_assessment_fit_assistive_session_record_and_progress(ui: Tab, api: Api) -> None:
    code = new_code("FLOW")
    pid = api.patient(code)["id"]
    page = ui.page
    login(ui)

    # 1. the assessment, its proposal edited, accepted
    ui.goto(f"#/patients/{pid}/assess")
    expect(page.get_by_label("Elbow", exact=True)).to_be_checked()
    page.locator("#assess-clock").select_option("fast")
    page.get_by_role("button", name="Start the assessment").click()
    table = page.locator("#assess-result table")
    expect(table).to_be_visible(timeout=180_000)
    upper = table.get_by_label("Elbow upper (°)", exact=True)
    assert float(upper.input_value()) > CAUTIOUS_UPPER + 5  # it reached more than we keep
    upper.fill(str(int(CAUTIOUS_UPPER)))
    page.get_by_role("button", name="Accept this range of motion").click()
    expect(page.locator("#assess-accepted")).to_be_visible()
    assert api.ok("GET", f"/patients/{pid}")["rom_upper_deg"][3] == CAUTIOUS_UPPER

    # 2. the library's exercise does not fit; a fitted copy does
    ui.goto("#/exercises/elbow-flexion")
    choose(page, "Patient", re.escape(code))
    page.get_by_role("button", name="Check for this patient").click()
    expect(page.locator(".check-result")).to_contain_text("Does not fit this patient")
    expect(page.locator(".check-result")).to_contain_text("Elbow")
    page.get_by_role("button", name="Make a copy that fits this patient").click()
    fitted = page.locator("#fit-result")
    expect(fitted).to_contain_text("It fits this patient.")
    expect(fitted).to_contain_text(re.compile(r"Elbow: 10° to 100° becomes \d+° to \d+°"))
    href = page.locator("#fit-open").get_attribute("href") or ""
    fid = href.rsplit("/", 1)[-1]
    copy = api.ok("GET", f"/exercises/{fid}")
    assert copy["name"] == f"Elbow flexion/extension (fitted to {code})", copy["name"]
    assert api.ok("GET", "/exercises/elbow-flexion")["id"] == "elbow-flexion"  # untouched

    # 3. an assistive session of the fitted copy, its assistance raised live
    page.get_by_role("link", name="New session", exact=True).click()
    expect(page).to_have_url(re.compile(r"#/sessions/new$"))
    expect(page.get_by_role("button", name="Create session", exact=True)).to_be_visible()
    choose(page, "Patient", re.escape(code))
    choose(page, "Mode", "assistive")
    choose(page, "Clock", "fast")
    choose(page, "Exercise", re.escape(f"fitted to {code}"))
    page.get_by_role("button", name="Create session", exact=True).click()
    expect(page).to_have_url(re.compile(r"#/sessions/\d+$"), timeout=60_000)
    m = re.search(r"#/sessions/(\d+)$", page.url)
    assert m, page.url
    sid = int(m.group(1))
    api.started.append(sid)  # e-stopped at the end, whatever happens
    assert api.ok("GET", f"/sessions/{sid}")["exercises"][0]["exercise_id"] == fid
    start(ui)
    page.get_by_role("button", name="More assistance", exact=True).click()
    expect(page.locator("#assist-value")).to_have_text("55 %")
    change = f"Assistance changed by {USERNAME}: 50 % → 55 %"
    expect(page.locator("#session-events li").filter(has_text=change)).to_have_count(1)
    _moves(api, sid)  # a part of the movement done, then the therapist stops it
    page.get_by_role("button", name="Stop", exact=True).click()
    expect(page.locator("#session-state")).to_have_text("stopped", timeout=START_S * 1000)

    # 4. the record: notes and pain
    ui.goto(f"#/history/{sid}")
    page.get_by_label("Session notes", exact=True).fill("Fitted elbow flexion; more help.")
    page.get_by_label("Pain before (0–10)", exact=True).fill("3")
    page.get_by_label("Pain after (0–10)", exact=True).fill("2")
    page.get_by_role("button", name="Save record", exact=True).click()
    expect(page.get_by_text("Record saved.", exact=True)).to_be_visible()

    # 5. the progress page: the session, its assistance, repetitions and pain
    ui.goto(f"#/patients/{pid}/progress")
    row = page.locator(f'table.course-sessions tbody tr[data-session="{sid}"]')
    expect(row).to_have_count(1)
    expect(row).to_contain_text("assistive, 55 % assistance")
    expect(row).to_contain_text(f"fitted to {code}")
    done = api.ok("GET", f"/sessions/{sid}")
    total = sum(x["repetitions"] for x in done["exercises"])
    expect(row.locator("td.reps")).to_have_text(f"{done['repetitions_done']} of {total}")
    expect(row.locator("td.participation")).to_have_text(re.compile(r"^(\d+ %|—)$"))
    expect(row).to_contain_text("3.0 / 10")
    expect(row).to_contain_text("2.0 / 10")
    expect(row.locator("td.num").first).to_have_text(re.compile(r"^\d+\.\d … \d+\.\d$"))
    ui.screenshot("workflow-progress")
