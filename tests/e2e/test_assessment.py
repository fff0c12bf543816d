"""Assessment with the robot in a real browser: on the simulated arm, fast-clock
assessments of the elbow — active range of motion (its progress with STOP shown for
its run, the measured range and the proposal, then the therapist accepts it and the
patient's record carries it), passive range of motion (the instruction in words while
the robot moves the arm, the range measured and what ended each sweep, the plot
against the device's limits, accepted) and isometric strength (the torques per
direction in the table and the plot, nothing to accept). Waits are Playwright
timeouts (bounded)."""

from __future__ import annotations

import re

import pytest

from plant.human import ISOMETRIC_MAX_TORQUE, PASSIVE_ROM_DEG, TRUE_ROM_DEG

from .conftest import Api, Tab, expect, login, new_code, readme_image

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
    expect(page.get_by_label("Elbow", exact=True)).to_be_checked()
    page.locator("#assess-clock").select_option("fast")
    page.get_by_role("button", name="Start the assessment").click()
    # STOP is there for the run, as on the live page
    expect(page.locator("#estop")).to_be_visible(timeout=60_000)
    table = page.locator("#assess-result table")
    expect(table).to_be_visible(timeout=180_000)
    expect(page.locator("#assess-status")).to_have_text("Completed")
    row = table.locator("tbody tr").first
    expect(row).to_contain_text("Elbow")
    upper = float(row.get_by_label("Elbow upper (°)", exact=True).input_value())
    lower = float(row.get_by_label("Elbow lower (°)", exact=True).input_value())
    assert abs(upper - TRUE_ROM_DEG[3][1]) < 5.0 and abs(lower - TRUE_ROM_DEG[3][0]) < 5.0
    table.scroll_into_view_if_needed()
    shot = ui.screenshot("assessment-1280x800")
    readme_image(shot, "ui-assessment.png")
    page.get_by_role("button", name="Accept this range of motion").click()
    expect(page.locator("#assess-accepted")).to_be_visible()
    after = api.ok("GET", f"/patients/{pid}")
    assert after["rom_upper_deg"][3] == upper and after["rom_lower_deg"][3] == lower
    expect(page.locator("#assess-list")).to_contain_text("accepted")


def _start(ui: Tab, pid: int, kind: str) -> None:
    page = ui.page
    login(ui)
    ui.goto(f"#/patients/{pid}/assess")
    page.get_by_label("Assessment").select_option(kind)
    page.locator("#assess-clock").select_option("fast")
    page.get_by_role("button", name="Start the assessment").click()


def test_passive_rom_assessment_shows_the_range_against_the_device(ui: Tab, api: Api) -> None:
    pid = api.patient(new_code("PROM"))["id"]
    page = ui.page
    _start(ui, pid, "rom-passive")
    expect(page.locator("#assess-how")).to_contain_text("The patient relaxes")
    # the phase in words while the robot moves the relaxed elbow
    expect(page.locator("#assess-instruction")).to_contain_text(
        "Relax your elbow: the robot", timeout=60_000
    )
    table = page.locator("#assess-result table")
    expect(table).to_be_visible(timeout=180_000)
    expect(page.locator("#assess-result h2")).to_have_text("Passive range of motion: results")
    row = table.locator("tbody tr").first
    expect(row).to_contain_text("lower: the patient's resistance; upper: the patient's resistance")
    expect(row).to_contain_text("0° to 120°")  # the device's range beside it
    upper = float(row.get_by_label("Elbow upper (°)", exact=True).input_value())
    lower = float(row.get_by_label("Elbow lower (°)", exact=True).input_value())
    assert abs(upper - PASSIVE_ROM_DEG[3][1]) < 5.0 and abs(lower - PASSIVE_ROM_DEG[3][0]) < 5.0
    # the plot: the measured bar inside the device's track, for the elbow only
    plot = page.locator("#assess-plot")
    expect(plot).to_be_visible()
    expect(plot.locator("g[data-joint]")).to_have_count(1)
    track = plot.locator("g[data-joint='3'] rect").first.bounding_box()
    bar = plot.locator("g[data-joint='3'] rect.measured").bounding_box()
    assert track and bar
    # the bar spans lower..upper of the device's 0..120° track
    share = bar["width"] / track["width"]
    assert abs(share - (PASSIVE_ROM_DEG[3][1] - PASSIVE_ROM_DEG[3][0]) / 120.0) < 0.05
    plot.scroll_into_view_if_needed()
    assert ui.screenshot("assessment-passive-1280x800").exists()
    page.get_by_role("button", name="Accept this range of motion").click()
    expect(page.locator("#assess-accepted")).to_be_visible()
    after = api.ok("GET", f"/patients/{pid}")
    assert after["rom_upper_deg"][3] == upper and after["rom_lower_deg"][3] == lower
    expect(page.locator("#assess-list")).to_contain_text("Passive range of motion, Elbow")


def test_strength_assessment_shows_torques_per_direction(ui: Tab, api: Api) -> None:
    pid = api.patient(new_code("STR"))["id"]
    page = ui.page
    _start(ui, pid, "strength")
    expect(page.locator("#estop")).to_be_visible(timeout=60_000)
    table = page.locator("#assess-result table")
    expect(table).to_be_visible(timeout=180_000)
    expect(page.locator("#assess-result h2")).to_have_text("Strength (isometric): results")
    row = table.locator("tbody tr").first
    expect(row).to_contain_text("Elbow")
    expect(row).to_contain_text("60°")  # held at the middle of the range (0–120°)
    up = float(row.locator("td[data-dir='up']").inner_text().split()[0])
    down = float(row.locator("td[data-dir='down']").inner_text().split()[0])
    assert abs(up - ISOMETRIC_MAX_TORQUE[3][1]) <= 0.10 * ISOMETRIC_MAX_TORQUE[3][1]
    assert abs(down - ISOMETRIC_MAX_TORQUE[3][0]) <= 0.10 * ISOMETRIC_MAX_TORQUE[3][0]
    plot = page.locator("#assess-plot")
    up_bar = plot.locator("rect.bar-up").bounding_box()
    down_bar = plot.locator("rect.bar-down").bounding_box()
    assert up_bar and down_bar
    assert abs(down_bar["width"] / up_bar["width"] - down / up) < 0.02  # one N·m scale
    expect(plot).to_contain_text(f"up {up:.1f} N·m")
    expect(page.get_by_role("button", name="Accept this range of motion")).to_have_count(0)
    expect(page.locator("#assess-list")).to_contain_text("Strength (isometric), Elbow")
    expect(page.locator("#assess-list")).to_contain_text(f"up {up:.1f} N·m")
    plot.scroll_into_view_if_needed()
    assert ui.screenshot("assessment-strength-1280x800").exists()
