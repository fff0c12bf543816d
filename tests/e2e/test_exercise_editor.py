"""The exercise editor in a real browser: from the library, a new exercise's waypoints
(joints by name, degrees) are edited and the plot follows at once; a patient's range is
drawn; it is saved as a custom exercise; a waypoint past the device's limit is refused
with the server's words in that very cell. Waits are Playwright timeouts (bounded)."""

from __future__ import annotations

import re

import pytest

from .conftest import Api, Tab, expect, from_the_library, hook, new_code

pytestmark = pytest.mark.e2e


def _named(api: Api, name: str) -> list[dict]:
    return [x for x in api.ok("GET", "/exercises?limit=500")["items"] if x["name"] == name]


def test_edit_a_waypoint_see_the_plot_save_and_see_a_limit_refused(ui: Tab, api: Api) -> None:
    patient = api.patient(new_code("EDIT"))
    page = ui.page
    from_the_library(ui, "New exercise", "Exercise editor")
    plot = page.locator("#editor-plot")
    expect(plot).to_have_attribute("data-joint", "3")  # the elbow, by default
    expect(plot).to_have_attribute("data-peak", "90.0")
    expect(plot.locator("canvas")).to_have_count(1)
    before = hook(ui)["plotUpdates"]
    # the second waypoint's elbow: joints are named in words, values in degrees
    row = page.locator("#editor-waypoints tbody tr").nth(1)
    elbow = row.get_by_label("Elbow (°)")
    elbow.fill("100")
    expect(plot).to_have_attribute("data-peak", "100.0")
    assert hook(ui)["plotUpdates"] > before
    # a patient's range of motion is drawn with the device's limits
    page.locator("#editor-patient").select_option(str(patient["id"]))
    lo, hi = patient["rom_lower_deg"][3], patient["rom_upper_deg"][3]
    expect(plot).to_have_attribute("data-patient", f"{lo:.0f} to {hi:.0f}")
    page.get_by_label("Name", exact=True).fill("Elbow to 100°")
    page.get_by_role("button", name="Save as a custom exercise").click()
    expect(page.locator("#editor-saved")).to_contain_text("Saved “Elbow to 100°”")
    made = _named(api, "Elbow to 100°")
    assert len(made) == 1 and made[0]["kind"] == "custom"
    # past the device's limit: refused, the message in the cell, in words and degrees
    elbow.fill("150")
    expect(plot).to_have_attribute("data-peak", "150.0")
    page.get_by_role("button", name="Save as a custom exercise").click()
    expect(page.locator("#editor-alert")).to_contain_text("Not saved")
    cell = elbow.locator("xpath=..")
    expect(cell.locator(".field-error")).to_contain_text(
        re.compile(r"^Elbow: 150° is past the device's limit of \d+°\.$")
    )
    expect(elbow).to_have_attribute("aria-invalid", "true")
    ui.screenshot("editor-1280x800")  # into the artifacts, to look at
    assert len(_named(api, "Elbow to 100°")) == 1  # nothing more was stored
    assert not ui.page_errors and not ui.outside_urls()
