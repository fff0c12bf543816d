"""The live view's layout: STOP in view and the plots fitting at tablet width, no layout
shift while frames stream, the keyboard path to STOP, labelled inputs, and no request
to another host on any page."""

from __future__ import annotations

import re

import pytest

from .conftest import (
    TABLET,
    Api,
    Tab,
    box,
    expect,
    inside,
    live_running,
    login,
    state,
    wait_streaming,
)

pytestmark = pytest.mark.e2e

JOINTS = 7
WATCHED = ("#estop", "#session-state", "#error-plots", "#torque-plot", "#viewer-box")
LAYOUT_SHIFTS = """() => {
  window.__e2eShifts = [];
  new PerformanceObserver((list) => {
    for (const e of list.getEntries()) {
      window.__e2eShifts.push({
        value: e.value, at: e.startTime, input: e.hadRecentInput,
        sources: (e.sources || []).map((s) => s.node
          ? (s.node.id ? "#" + s.node.id : s.node.nodeName) : "?"),
      });
    }
  }).observe({type: "layout-shift", buffered: true});
}"""
UNLABELLED = """(els) => els.filter((e) => {
  const visible = !!(e.offsetWidth || e.offsetHeight || e.getClientRects().length);
  if (!visible || e.type === "hidden") return false;
  const named = (e.labels && e.labels.length > 0) || e.getAttribute("aria-label")
    || e.getAttribute("aria-labelledby") || e.getAttribute("title");
  return !named;
}).map((e) => e.outerHTML.slice(0, 120))"""


def _assert_no_shift_while_streaming(tab: Tab) -> None:
    """Frames stream for ~1 s: the watched boxes stay put, the layout-shift sum is ~0
    (the page was opened with ``LAYOUT_SHIFTS`` as an init script)."""
    page = tab.page
    wait_streaming(tab)  # streaming; the plots have their first data
    page.wait_for_timeout(600)  # past the 500 ms "recent input" of the Start click
    t0 = page.evaluate("() => performance.now()")
    before = {sel: box(tab, sel) for sel in WATCHED}
    after_counts = wait_streaming(tab, more=30)  # ~1 s of frames at 30 Hz
    after = {sel: box(tab, sel) for sel in WATCHED}
    expect(state(tab)).to_have_text("running")
    assert after_counts["plotUpdates"] > 0
    moved = {s: (before[s], after[s]) for s in WATCHED if before[s] != after[s]}
    assert not moved, f"moved while streaming: {moved}"
    shifts = page.evaluate("(t0) => window.__e2eShifts.filter((s) => s.at >= t0)", t0)
    total = sum(s["value"] for s in shifts if not s["input"])
    assert total < 1e-3, f"layout shift {total:.4f} while streaming: {shifts[:5]}"


def test_tablet_stop_in_view_plots_fit_and_no_layout_shift(tablet: Tab, api: Api) -> None:
    page = tablet.page
    width, height = TABLET
    page.add_init_script(script=f"({LAYOUT_SHIFTS})()")
    live_running(tablet, api)
    _assert_no_shift_while_streaming(tablet)
    page.evaluate("() => window.scrollTo(0, 0)")
    stop = page.locator("#estop")
    expect(stop).to_be_visible()
    expect(stop).to_be_in_viewport(ratio=1.0)
    assert inside(box(tablet, "#estop"), width, height), box(tablet, "#estop")
    page.evaluate("() => window.scrollTo(0, document.body.scrollHeight)")  # STOP stays
    expect(stop).to_be_in_viewport(ratio=1.0)
    assert page.evaluate("() => document.documentElement.scrollWidth") <= width, (
        "the page scrolls sideways at tablet width"
    )
    plots = page.locator("#error-plots .uplot")
    expect(plots).to_have_count(JOINTS)
    for sel in ("#error-plots", "#torque-plot", "#viewer-box"):
        assert inside(box(tablet, sel), width), (sel, box(tablet, sel))
    for i in range(JOINTS):
        b = plots.nth(i).bounding_box()
        assert b is not None and b["width"] > 0 and b["height"] > 0, (i, b)
        assert inside(b, width), (i, b)
    page.evaluate("() => window.scrollTo(0, 0)")
    tablet.screenshot("live-800x1280")


def test_desktop_streaming_causes_no_layout_shift(ui: Tab, api: Api) -> None:
    ui.page.add_init_script(script=f"({LAYOUT_SHIFTS})()")
    live_running(ui, api)
    _assert_no_shift_while_streaming(ui)


def test_tab_from_the_top_of_the_live_page_reaches_stop_first(ui: Tab, api: Api) -> None:
    page = ui.page
    live_running(ui, api)
    page.reload()  # the live page, freshly loaded: focus at the top of the document
    expect(state(ui)).to_have_text("running", timeout=60_000)
    expect(page.locator("#estop")).to_be_visible()
    page.keyboard.press("Tab")
    focused = page.evaluate("() => document.activeElement && document.activeElement.id")
    assert focused == "estop", f"the first Tab stop is #{focused}, not #estop"
    expect(page.locator("#estop")).to_be_focused()
    page.keyboard.press("Enter")  # a keyboard press of the focused STOP stops
    expect(state(ui)).to_have_text("stopped")


CONTRACT_LABELS = {
    "#/login": ["Username", "Password"],
    "#/patients/new": ["Patient code"],
    "#/sessions/new": [
        "Patient",
        "Mode",
        "Controller",
        "Clock",
        "Exercise",
        "Repetitions",
        "Speed",
    ],
}


def test_inputs_have_labels(ui: Tab, api: Api) -> None:
    page = ui.page
    ui.goto("#/login")
    for label in CONTRACT_LABELS["#/login"]:
        expect(page.get_by_label(label, exact=True)).to_have_count(1)
    assert page.locator("input, select, textarea").evaluate_all(UNLABELLED) == []
    login(ui)
    api.patient()  # so that the session form has a patient to offer
    for route in ("#/patients/new", "#/sessions/new"):
        ui.goto(route)
        for label in CONTRACT_LABELS[route]:
            field = page.get_by_label(label, exact=True)
            expect(field).to_have_count(1)
            expect(field).to_be_visible()
            expect(field).to_be_editable()
        unlabelled = page.locator("input, select, textarea").evaluate_all(UNLABELLED)
        assert unlabelled == [], (route, unlabelled)


def test_every_page_loads_from_this_server_only_and_without_errors(ui: Tab, api: Api) -> None:
    """Signed in, every route: no request to another host, no asset that fails to load,
    no uncaught script error (pages with a 3D view excepted: the viser client's own
    errors are the 3D view's, see test_live)."""
    patient = api.patient()
    sid = api.session(patient["id"])
    page = ui.page
    login(ui)
    errors: dict[str, list[str]] = {}
    for route, has_3d in (  # the 3D views last: their iframe's errors can arrive late
        ("#/patients", False),
        (f"#/patients/{patient['id']}", False),
        ("#/patients/new", False),
        ("#/exercises", False),
        ("#/sessions/new", False),
        ("#/history", False),
        (f"#/history/{sid}", False),
        ("#/exercises/elbow-flexion", True),
        (f"#/sessions/{sid}", True),
    ):
        before = len(ui.page_errors)
        ui.goto(route)
        expect(page.get_by_role("button", name="Sign out", exact=True)).to_be_visible()
        page.wait_for_timeout(400)  # what the page loads after its first paint
        if not has_3d and len(ui.page_errors) > before:
            errors[route] = ui.page_errors[before:]
    for name in ("Patients", "Exercises", "New session", "History"):
        link = page.get_by_role("link", name=name, exact=True)
        link.click()
        expect(page).to_have_url(re.compile(re.escape(link.get_attribute("href") or "?") + "$"))
    assert any(u.startswith(ui.server.origin + "/api/v1/") for u in ui.urls), ui.urls
    assert not ui.outside_urls(), ui.outside_urls()
    assets = [(c, u) for c, u in ui.failed if "/api/v1/" not in u and "ERR_ABORTED" not in u]
    assert not assets, f"assets that did not load: {assets}"
    assert not errors, f"uncaught script errors: {errors}"
