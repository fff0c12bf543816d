"""Teach and replay in a real browser, on the simulated arm and the fast clock: from the
library, a recording is started for a patient (STOP shown for its run) while a
simulated therapist's hand demonstrates elbow flexion; the recording is plotted with
the demonstration's start and end as the trim; a reversed trim is refused next to its
field, in words; the trimmed, smoothed movement is saved as a custom exercise that fits
the patient and opens in the library. Waits are Playwright timeouts (bounded)."""

from __future__ import annotations

import pytest

from .conftest import Api, Tab, expect, from_the_library, new_code

pytestmark = pytest.mark.e2e


def test_record_trim_smooth_and_save_a_demonstrated_movement(ui: Tab, api: Api) -> None:
    patient = api.patient(new_code("TEACH"))
    page = ui.page
    from_the_library(ui, "Record a movement", "Record a movement (teach and replay)")
    page.locator("#teach-patient").select_option(str(patient["id"]))
    page.locator("#teach-clock").select_option("fast")
    expect(page.locator("#teach-demo")).to_have_value("elbow-flexion")
    page.get_by_role("button", name="Start recording").click()
    expect(page.locator("#estop")).to_be_visible(timeout=60_000)  # STOP for the run
    trim = page.locator("#teach-trim")
    expect(trim).to_be_visible(timeout=180_000)
    expect(page.locator("#teach-status")).to_have_text("Completed")
    expect(trim.locator("#teach-plot canvas")).to_have_count(1)
    start = float(page.locator("#trim-start").input_value())
    end = float(page.locator("#trim-end").input_value())
    assert 0.0 < start < end  # the demonstration's, after the hand's approach
    # a reversed trim: refused next to the end's field, in words
    page.locator("#trim-end").fill(f"{start - 1:.2f}")
    page.get_by_role("button", name="Save as a custom exercise").click()
    expect(page.locator("#trim-end-err")).to_contain_text("must come after the start")
    page.locator("#trim-end").fill(f"{end:.2f}")
    page.locator("#trim-name").fill("Elbow, demonstrated")
    page.get_by_role("button", name="Save as a custom exercise").click()
    saved = page.locator("#teach-saved")
    expect(saved).to_contain_text("Saved “Elbow, demonstrated”", timeout=60_000)  # fitted first
    expect(saved).to_contain_text("It fits this patient")
    trim.scroll_into_view_if_needed()
    ui.screenshot("teach-1280x800")  # into the artifacts, to look at
    page.locator("#teach-open").click()
    expect(page.get_by_role("heading", name="Elbow, demonstrated", exact=True)).to_be_visible()
    expect(page.locator("#preview-plot canvas")).to_have_count(1)
    # the editor opens a copy of it: its waypoints (one every 0.1 s) and its name
    page.get_by_role("link", name="Edit a copy").click()
    expect(page.get_by_role("heading", name="Exercise editor")).to_be_visible()
    expect(page.get_by_label("Name", exact=True)).to_have_value("Elbow, demonstrated (edited)")
    assert page.locator("#editor-waypoints tbody tr").count() > 50
    expect(page.locator("#editor-plot")).to_have_attribute("data-drawn", "path")
    assert not ui.page_errors and not ui.outside_urls()


def test_teaching_on_the_robot_asks_for_its_address_and_has_no_demonstration(
    ui: Tab, api: Api
) -> None:
    """The teach form's place to run: the robot's fields (as the session form's), the
    clock held to real time, no demonstration (hands guide the robot); a missing
    address is refused next to its field before anything is sent, and the server's
    check of the address (outside the allowed networks) comes back in words."""
    patient = api.patient(new_code("TEACHR"))
    page = ui.page
    from_the_library(ui, "Record a movement", "Record a movement (teach and replay)")
    page.locator("#teach-patient").select_option(str(patient["id"]))
    page.locator("#teach-clock").select_option("fast")
    expect(page.get_by_label("Robot host", exact=True)).to_be_hidden()
    page.locator("select[name=plant]").select_option("hardware")
    expect(page.locator("#teach-clock")).to_have_value("realtime")
    expect(page.locator("#teach-demo")).to_be_disabled()
    expect(page.locator("#teach-demo")).to_have_value("")
    page.get_by_role("button", name="Start recording").click()
    host = page.get_by_label("Robot host", exact=True)
    expect(host).to_have_attribute("aria-invalid", "true")
    before = api.ok("GET", "/sessions")["total"]
    host.fill("203.0.113.5")  # TEST-NET-3: outside the allowed networks
    page.get_by_label("Robot port", exact=True).fill("9000")
    page.get_by_role("button", name="Start recording").click()
    expect(page.locator("form .alert")).to_contain_text("203.0.113.5")
    assert api.ok("GET", "/sessions")["total"] == before  # nothing was started
