"""A course of therapy in a real browser: a therapist finds a patient by its diagnosis,
sees the date of its last session, records notes, pain and fatigue on a finished
session and signs it off, then opens the progress page (trend plots with the sessions'
dates, two sessions side by side) and the printable course report.

Two short sessions run to their end on the simulated plant (``fast`` clock, one
repetition each) through the API, as in ``test_events``. The server's clinic time zone
is the default, UTC, so the dates the page must show are computed here from the API's
UTC timestamps (``en-GB``: "24 Dec 2026", "24 Dec 2026, 10:31"). Every wait is a
Playwright timeout or a bounded loop.
"""

from __future__ import annotations

import re
import time
from datetime import datetime
from typing import Any

import pytest

from .conftest import (
    START_S,
    USERNAME,
    Api,
    Tab,
    expect,
    login,
    new_code,
    patient_body,
    readme_image,
)

pytestmark = pytest.mark.e2e


def _ended(api: Api, sid: int, timeout_s: float = START_S + 120) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    s: dict[str, Any] = {}
    while time.monotonic() < deadline:
        s = api.ok("GET", f"/sessions/{sid}")
        if s["state"] in ("completed", "stopped", "faulted") and not s["live"]:
            return s
        time.sleep(0.25)
    raise AssertionError(f"session {sid} did not end: {s}")


def _run(api: Api, pid: int) -> dict[str, Any]:
    sid = api.session(pid, repetitions=1)
    api.ok("POST", f"/sessions/{sid}/start")
    return _ended(api, sid)


def _day(iso: str) -> str:
    d = datetime.fromisoformat(iso)  # UTC, the clinic's zone on this server
    return f"{d.day} {d:%b} {d.year}"


def _day_time(iso: str) -> str:
    d = datetime.fromisoformat(iso)
    return f"{_day(iso)}, {d:%H:%M}"


def test_a_course_of_therapy_notes_sign_off_progress_and_report(ui: Tab, api: Api) -> None:
    code = new_code("CRS")
    diagnosis = f"Hemiparesis after stroke {code}"
    body = {**patient_body(code), "diagnosis": diagnosis, "affected_side": "left"}
    pid = api.ok("POST", "/patients", json=body)["id"]
    api.patient()  # another patient, which the search must leave out
    first, second = _run(api, pid), _run(api, pid)
    assert first["state"] == second["state"] == "completed", (first, second)
    api.ok("PATCH", f"/sessions/{second['id']}", json={"pain_before": 3, "pain_after": 1})

    page = ui.page
    login(ui)
    # the patients page: found by its diagnosis, with the date of its last session
    ui.goto("#/patients")
    page.get_by_label("Search patients", exact=True).fill(diagnosis.upper())
    expect(page.get_by_text(f"1 patient match “{diagnosis.upper()}”", exact=True)).to_be_visible()
    row = page.locator("table.list tbody tr")
    expect(row).to_have_count(1)
    expect(row.locator("th")).to_have_text(code)
    expect(row.locator("td.diagnosis")).to_have_text(diagnosis)
    expect(row.locator("td.last-session")).to_have_text(_day(second["started_at"]))
    assert "q=" in page.url  # the search is kept in the address
    ui.screenshot("patients-1280x800")  # artifacts only: for a look
    row.get_by_role("link", name=code, exact=True).click()
    expect(page.locator("#last-session")).to_contain_text(
        f"Last session: {_day_time(second['started_at'])}"
    )
    expect(page.get_by_label("Diagnosis", exact=True)).to_have_value(diagnosis)
    expect(page.get_by_label("Affected side", exact=True)).to_have_value("left")

    # the first session's record: dates, then notes, pain and fatigue, then the sign-off
    ui.goto(f"#/history/{first['id']}")
    expect(page.locator(".session-dates")).to_contain_text(_day_time(first["started_at"]))
    page.get_by_label("Session notes", exact=True).fill("Good range today; tired at the end.")
    page.get_by_label("Pain before (0–10)", exact=True).fill("4")
    page.get_by_label("Pain after (0–10)", exact=True).fill("2.5")
    page.get_by_label("Fatigue (Borg CR10)", exact=True).select_option("3.5")
    page.get_by_role("button", name="Save record", exact=True).click()
    expect(page.get_by_text("Record saved.", exact=True)).to_be_visible()
    saved = api.ok("GET", f"/sessions/{first['id']}")
    assert (saved["pain_before"], saved["pain_after"], saved["fatigue"]) == (4, 2.5, 3.5)
    assert saved["notes"] == "Good range today; tired at the end." and not saved["signed_off_at"]
    page.get_by_role("button", name="Sign off", exact=True).click()
    expect(page.locator("#sign-off")).to_contain_text(f"Signed off by {USERNAME} on ")
    expect(page.get_by_label("Pain after (0–10)", exact=True)).to_be_disabled()
    signed = api.ok("GET", f"/sessions/{first['id']}")
    assert signed["signed_off_by"] == USERNAME and signed["signed_off_at"], signed
    expect(page.locator("#sign-off")).to_contain_text(_day_time(signed["signed_off_at"]))
    page.locator("#record-h").scroll_into_view_if_needed()
    ui.screenshot("record-1280x800")
    # the history list shows when each session ran, and the sign-off
    ui.goto("#/history")
    link = page.get_by_role("link", name=f"Session {first['id']}", exact=True)
    listed = page.locator("tbody tr", has=link)
    expect(listed.locator("td.when")).to_have_text(_day_time(first["started_at"]))
    expect(listed).to_contain_text(f"Signed off ({USERNAME})")

    # the progress page: three trend plots over the two sessions' dates, side by side
    ui.goto(f"#/patients/{pid}/progress")
    plots = page.locator("#progress-plots .uplot")
    expect(plots).to_have_count(3)  # range reached, tracking error, pain and fatigue
    dates = ",".join(_day(s["started_at"]) for s in (first, second))
    for box in page.locator("#progress-plots .plot-trend").all():
        expect(box).to_have_attribute("data-dates", dates)
    expect(page.locator("#progress-plots")).to_contain_text("Elbow")  # the elbow moved, by name
    rows = page.locator("table.course-sessions tbody tr")
    expect(rows).to_have_count(2)
    expect(rows.nth(0).locator("th")).to_have_text(_day_time(first["started_at"]))
    expect(rows.nth(0)).to_contain_text("2.5 / 10")
    compare = page.locator("#compare-table table")
    expect(compare.locator("caption")).to_have_text(
        f"Session {first['id']} beside session {second['id']}"
    )
    elbow = compare.locator("tr", has_text="Elbow: range reached (°)")
    expect(elbow).to_have_count(1)
    cells = elbow.locator("td").all_inner_texts()
    assert all(re.fullmatch(r"-?\d+\.\d … \d+\.\d", c) for c in cells[:2]), cells
    expect(compare.locator("tr", has_text="Pain after (VAS)").locator("td.change")).to_have_text(
        "-1.5"
    )
    page.get_by_label("First session", exact=True).select_option(str(second["id"]))
    expect(compare.locator("caption")).to_have_text(
        f"Session {second['id']} beside session {second['id']}"
    )
    page.get_by_label("First session", exact=True).select_option(str(first["id"]))
    shot = ui.screenshot("progress-1280x800")
    full = shot.with_name(shot.stem + "-full.png")  # the trends and the comparison
    page.screenshot(path=str(full), full_page=True)
    readme_image(full, "ui-progress.png")

    # a period without these sessions: none listed
    page.get_by_label("To", exact=True).fill("2000-01-01")
    page.get_by_role("button", name="Show", exact=True).click()
    expect(page.locator("#progress-range")).to_contain_text("Up to 1 Jan 2000: 0 sessions")
    expect(page.locator("#progress-plots")).to_have_count(0)

    # the printable course report
    ui.goto(f"#/patients/{pid}/report")
    expect(page.get_by_role("heading", name=f"Course report: patient {code}")).to_be_visible()
    expect(page.locator("#course-range")).to_contain_text(
        "All sessions · 2 sessions · dates in UTC"
    )
    expect(page.locator(".course-report .uplot")).to_have_count(3)
    expect(page.locator("table.course-sessions")).to_contain_text("Good range today")
    page.screenshot(path=str(ui.screenshot("report").with_suffix(".full.png")), full_page=True)
    assert not ui.page_errors, ui.page_errors
    assert not ui.outside_urls(), ui.outside_urls()


def test_the_patients_page_finishing_after_the_user_left_keeps_the_new_address(
    ui: Tab,
) -> None:
    """The patients page keeps its search in the address; if it finishes loading after
    the user has moved on, it must not take the address back to ``#/patients`` (it did:
    a live session's page, reloaded under load in CI, came back as the patients list).
    The page waits for the clinic's time zone before its first search: that answer is
    held in the browser until the user is elsewhere, then released."""
    page = ui.page
    held: list[Any] = []
    clinic = re.compile(r".*/api/v1/clinic$")
    page.route(clinic, lambda route: held.append(route))
    login(ui)  # lands on #/patients, which now waits for the held /clinic answer
    deadline = time.monotonic() + 30
    while not held:
        assert time.monotonic() < deadline, "the patients page never asked for the clinic"
        page.wait_for_timeout(50)
    page.get_by_role("link", name="Exercises", exact=True).click()
    expect(page.get_by_role("heading", name="Exercises", exact=True)).to_be_visible()
    # the patients page's first search follows the released answer: wait for it
    with page.expect_request(re.compile(r".*/api/v1/patients\?.*"), timeout=30_000):
        for route in held:
            route.continue_()
    page.unroute(clinic)
    assert page.evaluate("() => location.hash") == "#/exercises"
    expect(page.get_by_role("heading", name="Exercises", exact=True)).to_be_visible()
