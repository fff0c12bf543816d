"""Assessment with the robot in a real browser: on the simulated arm, a fast-clock
active range-of-motion assessment of the elbow, its progress with STOP shown for its
run, the measured range and the proposal, then the therapist accepts it and the
patient's record carries it. Waits are Playwright timeouts (bounded)."""

from __future__ import annotations

import os
import re
import shutil

import pytest

from plant.human import TRUE_ROM_DEG

from .conftest import ROOT, Api, Tab, expect, login, new_code

pytestmark = pytest.mark.e2e


def test_active_rom_assessment_then_accept(ui: Tab, api: Api) -> None:
    patient = api.patient(new_code("ASSESS"))
    pid = patient["id"]
    page = ui.page
    login(ui)
    ui.goto(f"#/patients/{pid}/assess")
    expect(
        page.get_by_role("heading", name=re.compile("Assessment with the robot"))
    ).to_be_visible()
    expect(page.get_by_label("J4 elbow flexion/extension")).to_be_checked()
    page.locator("#assess-clock").select_option("fast")
    page.get_by_role("button", name="Start the assessment").click()
    # STOP is there for the run, as on the live page
    expect(page.locator("#estop")).to_be_visible(timeout=60_000)
    table = page.locator("#assess-result table")
    expect(table).to_be_visible(timeout=180_000)
    expect(page.locator("#assess-status")).to_have_text("Completed")
    row = table.locator("tbody tr").first
    expect(row).to_contain_text("J4 elbow flexion/extension")
    upper = float(row.get_by_label("J4 elbow flexion/extension upper (°)").input_value())
    lower = float(row.get_by_label("J4 elbow flexion/extension lower (°)").input_value())
    assert abs(upper - TRUE_ROM_DEG[3][1]) < 5.0 and abs(lower - TRUE_ROM_DEG[3][0]) < 5.0
    table.scroll_into_view_if_needed()
    shot = ui.screenshot("assessment-1280x800")
    if os.environ.get("EXOREHAB_UPDATE_SCREENSHOTS") == "1":
        (ROOT / "docs" / "img").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, ROOT / "docs" / "img" / "ui-assessment.png")
    page.get_by_role("button", name="Accept this range of motion").click()
    expect(page.locator("#assess-accepted")).to_be_visible()
    after = api.ok("GET", f"/patients/{pid}")
    assert after["rom_upper_deg"][3] == upper and after["rom_lower_deg"][3] == lower
    expect(page.locator("#assess-list")).to_contain_text("accepted")
