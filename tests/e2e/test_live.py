"""The therapist's main flow in a real browser, and the emergency stop.

Sign in → create a patient → set up a passive elbow-flexion session on the simulated
plant (``fast`` clock: the same 1 kHz loop, unpaced) → Start → the 3D arm appears in
the viser iframe and the error plots redraw as frames stream → STOP → the session is
``stopped`` and latched (``app/runtime/worker.py``: an e-stop turns torque off within
the period, latches, and lands in ``stopped``) → the recorded telemetry has zero
torque after the stop. Every wait is a Playwright timeout or a bounded loop.
"""

from __future__ import annotations

import csv
import io
import re
import time
from typing import Any

import pytest

from .conftest import (
    REPETITIONS,
    START_S,
    Api,
    Tab,
    arm_nodes,
    choose,
    dismiss_viewer_notices,
    expect,
    live_running,
    login,
    new_code,
    readme_image,
    start,
    state,
    wait_streaming,
)

pytestmark = pytest.mark.e2e

JOINTS = 7
TAU = [f"tau_J{j}_Nm" for j in range(1, JOINTS + 1)]


def _fill_patient(page: Any, code: str) -> None:
    """The contract's "Patient code", and the fields ``PatientCreate`` requires."""
    page.get_by_label("Patient code", exact=True).fill(code)
    page.get_by_label(re.compile(r"^height\b", re.I)).fill("1.75")
    page.get_by_label(re.compile(r"^(body )?mass\b", re.I)).fill("75")
    page.get_by_label(re.compile(r"^(treated arm|arm side)$", re.I)).select_option("right")
    page.get_by_label(re.compile(r"\bMAS\b|ashworth", re.I)).select_option("0")


def create_patient(tab: Tab, code: str) -> None:
    page = tab.page
    page.get_by_role("link", name="Patients", exact=True).click()
    expect(page).to_have_url(re.compile(r"#/patients$"))
    tab.goto("#/patients/new")
    _fill_patient(page, code)
    page.get_by_role("button", name="Save patient", exact=True).click()
    expect(page).not_to_have_url(re.compile(r"#/patients/new$"))


def create_session(tab: Tab, code: str, clock: str = "fast", reps: int = REPETITIONS) -> int:
    page = tab.page
    page.get_by_role("link", name="New session", exact=True).click()
    expect(page).to_have_url(re.compile(r"#/sessions/new$"))
    choose(page, "Patient", re.escape(code))
    choose(page, "Mode", "passive")
    choose(page, "Controller", r"^adaptive \(paper\)$")  # words.js: rbf-ftsmc-pp
    choose(page, "Clock", clock)
    choose(page, "Exercise", "elbow")
    page.get_by_label("Repetitions", exact=True).fill(str(reps))
    page.get_by_label("Speed", exact=True).fill("1")
    page.get_by_role("button", name="Create session", exact=True).click()
    expect(page).to_have_url(re.compile(r"#/sessions/\d+$"), timeout=60_000)
    m = re.search(r"#/sessions/(\d+)$", page.url)
    assert m, page.url
    return int(m.group(1))


def telemetry(api: Api, sid: int, need_state: str, timeout_s: float = 15.0) -> list[dict]:
    """The session's telemetry CSV, once it holds rows in ``need_state`` (flushed ≤ 1 s)."""
    deadline = time.monotonic() + timeout_s
    while True:
        r = api.get(f"/sessions/{sid}/telemetry", params={"format": "csv"})
        rows = list(csv.DictReader(io.StringIO(r.text))) if r.status_code == 200 else []
        if any(x["state"] == need_state for x in rows) or time.monotonic() > deadline:
            return rows
        time.sleep(0.5)


def assert_torque_off_after_stop(rows: list[dict]) -> None:
    assert rows, "no telemetry"
    for col in TAU:
        assert col in rows[0], f"the telemetry CSV has no {col} column: {list(rows[0])}"
    running = [x for x in rows if x["state"] == "running"]
    assert running, "no telemetry while running"
    assert any(abs(float(x[c])) > 1e-6 for x in running for c in TAU), (
        "the torque was zero all along while running: the check below would be vacuous"
    )
    first_stop = next((i for i, x in enumerate(rows) if x["state"] == "stopped"), None)
    assert first_stop is not None, "no telemetry after the stop"
    after = rows[first_stop:]
    bad = [(x["t_s"], x["state"], [x[c] for c in TAU]) for x in after if x["state"] != "stopped"]
    assert not bad, f"the session moved on after the stop: {bad[:3]}"
    nonzero = [(x["t_s"], [x[c] for c in TAU]) for x in after if any(float(x[c]) != 0 for c in TAU)]
    assert not nonzero, f"torque after the e-stop: {nonzero[:3]}"


def test_main_flow_login_patient_session_viewer_plots_stop(ui: Tab, api: Api) -> None:
    page = ui.page
    login(ui)
    code = new_code("UI")
    create_patient(ui, code)
    patients = api.ok("GET", "/patients", params={"limit": 500})["items"]
    assert [p["code"] for p in patients].count(code) == 1, "the patient was not saved"

    sid = create_session(ui, code)
    api.started.append(sid)
    made = api.ok("GET", f"/sessions/{sid}")
    assert made["state"] == "idle" and made["clock"] == "fast" and made["mode"] == "passive"
    assert made["exercises"][0]["exercise_id"] == "elbow-flexion"
    assert made["exercises"][0]["repetitions"] == REPETITIONS

    start(ui)
    for sel in ("#fault", "#loop-health", "#error-plots", "#torque-plot", "#viewer-box"):
        expect(page.locator(sel)).to_be_attached()
    expect(page.locator("#loop-health")).to_be_visible()
    expect(page.locator("#error-plots .uplot")).to_have_count(JOINTS)  # one per joint
    expect(page.locator("#torque-plot .uplot")).to_have_count(1)
    names = arm_nodes(ui)
    assert names, "no /arm/ node in the 3D view"
    counts = wait_streaming(ui, more=30)  # ~1 s of frames: the plots have a trace
    assert counts["frames"] > 0 and counts["plotUpdates"] > 0
    expect(state(ui)).to_have_text("running")  # still running: STOP will stop a motion
    dismiss_viewer_notices(ui)  # for the picture: SwiftShader's notice, not the product's
    shot = ui.screenshot("live-1280x800")
    page.screenshot(path=str(shot.with_name(shot.stem + "-full.png")), full_page=True)
    readme_image(shot, "ui-live.png")

    stop = page.locator("#estop")
    expect(stop).to_have_text("STOP")
    expect(stop).to_have_attribute("aria-keyshortcuts", "Escape")
    stop.click()
    expect(state(ui)).to_have_text("stopped")
    expect(page.get_by_text(re.compile("latched", re.I)).filter(visible=True).first).to_be_visible()
    expect(page.locator("#fault")).to_contain_text(re.compile("emergency stop", re.I))
    s = api.ok("GET", f"/sessions/{sid}")
    assert s["state"] == "stopped" and s["latched"], s
    assert_torque_off_after_stop(telemetry(api, sid, "stopped"))
    assert not ui.outside_urls(), ui.outside_urls()


def test_escape_key_is_the_emergency_stop(ui: Tab, api: Api) -> None:
    sid = live_running(ui, api)
    wait_streaming(ui)
    ui.page.locator("body").press("Escape")  # focus anywhere on the page, not on STOP
    expect(state(ui)).to_have_text("stopped")
    s = api.ok("GET", f"/sessions/{sid}")
    assert s["state"] == "stopped" and s["latched"], s
    assert_torque_off_after_stop(telemetry(api, sid, "stopped"))


def test_rearm_after_stop_does_not_start_motion(ui: Tab, api: Api) -> None:
    page = ui.page
    sid = live_running(ui, api)
    page.locator("#estop").click()
    expect(state(ui)).to_have_text("stopped")
    rearm = page.get_by_role("button", name="Re-arm", exact=True)
    expect(rearm).to_be_visible()
    expect(rearm).to_be_enabled()
    rearm.click()  # asks first: a confirmation dialog, nothing re-armed yet
    dialog = page.get_by_role("dialog")
    expect(dialog).to_be_visible()
    expect(state(ui)).to_have_text("stopped")
    assert api.ok("GET", f"/sessions/{sid}")["state"] == "stopped"
    dialog.get_by_role("button", name="Confirm", exact=True).click()
    expect(state(ui)).to_have_text("armed", timeout=START_S * 1000)
    q0 = api.ok("GET", f"/sessions/{sid}")["loop_health"]["q"]
    time.sleep(1.0)  # a re-arm that started motion would be running by now
    expect(state(ui)).to_have_text("armed")
    s = api.ok("GET", f"/sessions/{sid}")
    assert s["state"] == "armed" and not s["latched"], s
    q1 = s["loop_health"]["q"]
    if q0 is not None and q1 is not None:
        assert max(abs(a - b) for a, b in zip(q0, q1, strict=True)) < 1e-6, (q0, q1)
    expect(page.get_by_role("button", name="Start", exact=True)).to_be_enabled()
    rows = telemetry(api, sid, "armed")  # braked after the re-arm: recorded, torque zero
    first_stop = next(i for i, x in enumerate(rows) if x["state"] == "stopped")
    after = rows[first_stop:]
    assert {x["state"] for x in after} == {"stopped", "armed"}, {x["state"] for x in after}
    assert all(float(x[c]) == 0 for x in after for c in TAU), "torque after the stop"
