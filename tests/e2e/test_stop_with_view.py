"""STOP and Escape while the 3D view renders the moving arm (issue 10, "In the browser").

Real mouse clicks on STOP (``page.mouse.click`` at its centre: no actionability wait,
as a hand would) and Escape pressed *inside* the 3D view's frame, with the arm drawn
and frames streaming. Each stop must be received and take effect: the e-stop request
is answered 200 and latched, the session is ``stopped`` and latched in the API, and
the recorded telemetry has zero torque after it. And how STOP presses
(``static/js/estop.js``): on the pointer's press (the click that follows sends nothing
more), on Escape and on Enter (a click without a pointer), each time the prepared
request handed to fetch before the page changes anything. How fast is measured in the
bench (``python -m app.bench_browser``), never asserted here.
"""

from __future__ import annotations

import json
import re
from typing import Any

import pytest

from .conftest import Api, Tab, arm_nodes, expect, live_running, state, viewer_frame, wait_streaming
from .test_live import assert_torque_off_after_stop, telemetry

pytestmark = pytest.mark.e2e

ESTOP_POST = re.compile(r"/estop(/[0-9]+)?/?$")


def _is_estop(r: Any) -> bool:
    """A STOP request (a Request) or its answer (a Response)."""
    request = getattr(r, "request", r)
    return request.method == "POST" and bool(ESTOP_POST.search(r.url))


def _assert_stopped(tab: Tab, api: Api, sid: int) -> None:
    expect(state(tab)).to_have_text("stopped")
    s = api.ok("GET", f"/sessions/{sid}")
    assert s["state"] == "stopped" and s["latched"], s
    assert_torque_off_after_stop(telemetry(api, sid, "stopped"))


def test_stop_clicks_are_received_while_the_3d_view_renders(ui: Tab, api: Api) -> None:
    page = ui.page
    sid = live_running(ui, api)
    assert arm_nodes(ui), "the 3D view shows no arm: the test would not exercise it"
    wait_streaming(ui, more=10)
    expect(state(ui)).to_have_text("running")
    b = page.locator("#estop").bounding_box()
    assert b is not None
    x, y = b["x"] + b["width"] / 2, b["y"] + b["height"] / 2
    answers = []
    for _ in range(3):  # the first stops the motion; the others press a latched stop
        with page.expect_response(_is_estop, timeout=60_000) as got:
            page.mouse.click(x, y)
        r = got.value
        assert r.status == 200, (r.url, r.status, r.text()[:200])
        body = r.json()
        assert body.get("latched") is True and body.get("state") == "stopped", body
        answers.append(body)
        page.wait_for_timeout(300)
    _assert_stopped(ui, api, sid)
    expect(page.locator("#estop-help")).to_have_text(re.compile("torque off", re.I))


def test_escape_inside_the_3d_view_presses_stop(ui: Tab, api: Api) -> None:
    """The view's frame has the keyboard focus: its Escape reaches STOP by postMessage
    (``app.viewer.client.FRAME_HEAD``; ``static/js/estop.js`` checks the source)."""
    sid = live_running(ui, api)
    assert arm_nodes(ui)
    wait_streaming(ui)
    frame = viewer_frame(ui)
    with ui.page.expect_response(_is_estop, timeout=60_000) as got:
        frame.locator("body").press("Escape")
    assert got.value.status == 200
    _assert_stopped(ui, api, sid)


# Records, for every STOP request handed to fetch, what the page showed at that moment
# and the request itself (estop.js calls the global fetch at press time).
STOP_PROBE = """() => {
  window.__stopSeen = [];
  const fetch0 = window.fetch;
  window.fetch = function (input, init) {
    if (init && init.method === "POST" && /\\/estop\\//.test(String(input)))
      window.__stopSeen.push({
        help: document.getElementById("estop-help").textContent,
        pressed: document.getElementById("estop").classList.contains("pressed"),
        body: init.body, type: (init.headers || {})["Content-Type"],
      });
    return fetch0.apply(this, arguments);
  };
}"""


def test_stop_presses_on_pointerdown_escape_and_enter_with_the_prepared_request(
    ui: Tab, api: Api
) -> None:
    page = ui.page
    sid = live_running(ui, api)
    page.evaluate(STOP_PROBE)
    posts: list[str] = []
    page.on("request", lambda r: posts.append(r.url) if _is_estop(r) else None)
    b = page.locator("#estop").bounding_box()
    assert b is not None
    page.mouse.move(b["x"] + b["width"] / 2, b["y"] + b["height"] / 2)
    with page.expect_response(_is_estop, timeout=60_000) as got:
        page.mouse.down()  # the press alone stops: no release waited for
    assert got.value.status == 200 and got.value.json().get("latched") is True
    page.mouse.up()  # its click is not a second press
    with page.expect_response(_is_estop, timeout=60_000):
        page.keyboard.press("Escape")
    assert len(posts) == 2, posts  # the press and Escape; the click between sent nothing
    page.locator("#estop").focus()
    with page.expect_response(_is_estop, timeout=60_000):
        page.keyboard.press("Enter")  # a click without a pointer (detail 0) presses
    assert len(posts) == 3, posts
    seen = page.evaluate("() => window.__stopSeen")
    token = page.evaluate("() => sessionStorage.getItem('exorehab.token')")
    assert len(seen) == 3, seen
    for s in seen:  # handed to fetch before the page said anything about it
        assert not s["pressed"] and s["help"] != "Stopping…", s
        assert s["type"] == "text/plain" and json.loads(s["body"]) == {"token": token}, s
    _assert_stopped(ui, api, sid)
