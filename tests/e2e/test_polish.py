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

from typing import TYPE_CHECKING, Any

import pytest

from .conftest import (
    DESKTOP,
    Api,
    Tab,
    box,
    expect,
    inside,
    live_running,
    login,
    reading,
    state,
    wait_streaming,
)

if TYPE_CHECKING:
    from collections.abc import Callable

pytestmark = pytest.mark.e2e

TABLET_WIDE = (820, 1180)
JOINTS = 7


@pytest.mark.parametrize("language", ["en", "fr"])
def test_desktop_live_view_shows_all_seven_error_plots_without_scrolling(
    ui: Tab, api: Api, language: str
) -> None:
    """In either language (French words are longer: the frame and headings wrap)."""
    page = ui.page
    with reading(api, language):
        live_running(ui, api)
        expect(page.locator("html")).to_have_attribute("lang", language)
    wait_streaming(ui)
    page.evaluate("() => window.scrollTo(0, 0)")
    plots = page.locator("#error-plots .plot-err")
    expect(plots).to_have_count(JOINTS)
    width, height = DESKTOP
    boxes = [plots.nth(j).bounding_box() for j in range(JOINTS)]
    ui.screenshot("polish-live-1280x800")
    outside = [(j + 1, b) for j, b in enumerate(boxes) if not inside(b, width, height)]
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


SELECT_FITS = """(sel, skip) => {
  // every option's text fits the closed select (its width less padding and arrow), but
  // those of `skip` (values): names people typed, whose length is theirs
  const cs = getComputedStyle(sel);
  const ctx = document.createElement("canvas").getContext("2d");
  ctx.font = `${cs.fontWeight} ${cs.fontSize} ${cs.fontFamily}`;
  const room = sel.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight) - 20;
  return [...sel.options]
    .filter((o) => !skip.includes(o.value) && ctx.measureText(o.text).width > room)
    .map((o) => o.text);
}"""


@pytest.mark.parametrize("viewport", [DESKTOP, TABLET_WIDE], ids=["desktop", "tablet"])
def test_the_session_form_drop_downs_show_their_whole_text(
    open_page: Callable[[tuple[int, int]], Tab], api: Api, viewport: tuple[int, int]
) -> None:
    tab = open_page(viewport)
    page = tab.page
    api.patient()
    with reading(api, "fr"):  # French first: its words are the longer
        login(tab)
        tab.goto("#/sessions/new")
        expect(page.locator("form.session-form select[name=controller]")).to_be_visible()
        assert _clipped_selects(page, api) == {}, "French"
    page.locator("#language").select_option("en")
    expect(page.get_by_label("Controller", exact=True)).to_be_visible()
    assert _clipped_selects(page, api) == {}, "English"
    # plain words first; the engineering name beside the chosen controller
    controller = page.get_by_label("Controller", exact=True)
    expect(controller.locator("option:checked")).to_have_text("Adaptive (paper)")
    expect(page.locator(".field", has=controller).locator(".hint")).to_contain_text("RBF-FTSMC")
    assert page.evaluate("() => document.documentElement.scrollWidth") <= viewport[0]


def _clipped_selects(page: Any, api: Api) -> dict[str, Any]:
    """The session form's drop-downs whose options are cut off: the dashboard's words
    and the built-in library's names. Custom exercises are named by people (the other
    tests on this server make some, with long names), so theirs are not checked."""
    custom = [
        x["id"] for x in api.ok("GET", "/exercises?limit=500")["items"] if x["kind"] == "custom"
    ]
    selects = page.locator("form.session-form select")
    assert selects.count() >= 5
    clipped = {}
    for i in range(selects.count()):
        sel = selects.nth(i)
        if sel.is_visible():
            cut = sel.evaluate(SELECT_FITS, custom)
            if cut:
                clipped[sel.get_attribute("name") or str(i)] = cut
    return clipped


def test_tablet_patient_codes_and_the_exercise_table_fit(
    open_page: Callable[[tuple[int, int]], Tab], api: Api
) -> None:
    tab = open_page(TABLET_WIDE)
    page = tab.page
    width = TABLET_WIDE[0]
    code = api.patient("P-101")["code"] if not _has_code(api, "P-101") else "P-101"
    login(tab)
    tab.goto("#/patients")
    cell = page.locator("table th[scope=row]", has_text=code).first
    expect(cell).to_be_visible()
    # one line: the code's link (an inline box) has one fragment per line it spans
    lines = cell.locator("a").evaluate("(a) => a.getClientRects().length")
    assert lines == 1, f"{code} breaks over {lines} lines"
    tab.goto("#/exercises")
    table = page.locator("table.exercises")
    expect(table).to_be_visible()
    t, wrap = table.bounding_box(), page.locator(".table-wrap").first.bounding_box()
    assert t is not None and wrap is not None
    assert t["x"] + t["width"] <= wrap["x"] + wrap["width"] + 0.5, (t, wrap)  # not clipped
    assert wrap["x"] + wrap["width"] <= width + 0.5
    assert page.evaluate("() => document.documentElement.scrollWidth") <= width


def _has_code(api: Api, code: str) -> bool:
    items = api.get("/patients", params={"limit": 500}).json()["items"]
    return any(p["code"] == code for p in items)


def test_the_exercise_plot_legend_is_whole_and_ticks_read_plainly(ui: Tab, api: Api) -> None:
    page = ui.page
    login(ui)
    ui.goto("#/exercises/elbow-flexion")
    legend = page.locator("#preview-plot .u-legend")
    expect(legend).to_be_visible()
    plot_box, legend_box = box(ui, "#preview-plot"), legend.bounding_box()
    assert legend_box is not None
    assert legend_box["y"] + legend_box["height"] <= plot_box["y"] + plot_box["height"] + 0.5, (
        "the legend is clipped by its plot box",
        legend_box,
        plot_box,
    )
    # the ticks the plots draw (plots.js tickLabels) for steps that read "-0.0" or
    # "1e-4°" before: plain decimals, as many as the step needs
    got = page.evaluate(
        """async () => {
      const { tickLabels } = await import("/js/plots.js");
      return [
        tickLabels([-0.0001, 0, 0.0001], "°"),
        tickLabels([-0.05, -0.0, 0.05], "°"),
        tickLabels([-0.5, -0.25, 0, 0.25, 0.5], "°"),
        tickLabels([0, 2.5, 5, 7.5], " s"),
      ];
    }"""
    )
    assert got == [
        ["-0.0001°", "0°", "0.0001°"],
        ["-0.05°", "0°", "0.05°"],
        ["-0.50°", "-0.25°", "0°", "0.25°", "0.50°"],
        ["0 s", "2.5 s", "5.0 s", "7.5 s"],
    ], got
    flat = [label for labels in got for label in labels]
    assert not any("e-" in label or label.startswith("-0°") for label in flat), flat
