"""The 3D view in the live page: the arm can be seen, and nothing on screen hands out
the therapist's login.

The viser client runs in ``#viewer-box`` > ``iframe#viewer`` (``/viser/`` on the 3D
view's own origin, another port: cross-origin, so the tests evaluate in the frame
through Playwright);
the tests read its scene through ``window.__viserMutable`` (``nodeRefFromName``, the
camera, the canvas), as viser's own end-to-end tests do. Node names are
``app/viewer/scene.py``'s: ``/arm/sphere``, ``/arm/cylinder``, ``/arm/box``.
"""

from __future__ import annotations

import pytest

from .conftest import Api, Tab, arm_nodes, in_viewer, login, open_live, viewer_iframe

pytestmark = pytest.mark.e2e

SHOWN_TEXT = """(win) => {
  const doc = win.document;
  const shown = (e) => e.checkVisibility ? e.checkVisibility() : !!e.offsetParent;
  const values = [...doc.querySelectorAll("input, textarea")].filter(shown).map((e) => e.value);
  return values.concat([doc.body ? doc.body.innerText : ""]);
}"""


def test_the_bearer_token_is_not_displayed(ui: Tab, api: Api) -> None:
    """No visible text or field holds the bearer token, the 3D view's panel included
    (viser shows its server URL in an input: a click there reveals the whole URL): a
    screenshot or a look over the shoulder must not hand out the therapist's login."""
    sid = api.session(api.patient()["id"])
    login(ui)
    token = ui.page.evaluate(
        "() => Object.values(sessionStorage).find((v) => /^[\\w-]+\\.[\\w-]+\\.[\\w-]+$/.test(v))"
    )
    assert token, "no bearer token in sessionStorage"
    open_live(ui, sid)
    arm_nodes(ui)  # the 3D view is up, its panel drawn
    ui.page.wait_for_timeout(500)
    page_text = ui.page.evaluate(f"() => ({SHOWN_TEXT})(window)")
    shown = {"page": page_text, "3D view": in_viewer(ui, SHOWN_TEXT)}
    for where, texts in shown.items():
        leaks = [t[:80] for t in texts if token[-16:] in t]
        assert not leaks, f"a visible field or text of the {where} holds the token: {leaks}"


# Where each part of the arm is drawn: its bounding box's centre, projected by the
# viser camera onto the WebGL canvas, and the element on top at that point.
ARM_ON_SCREEN = """(win, prefix) => {
  const m = win.__viserMutable, doc = win.document;
  const canvas = m.canvas, rect = canvas.getBoundingClientRect();
  const parts = [];
  for (const [name, node] of Object.entries(m.nodeRefFromName)) {
    if (!name.startsWith(prefix) || !node) continue;
    node.traverse((o) => {
      if (!o.isMesh || (o.isInstancedMesh && o.count === 0)) return;
      if (o.isInstancedMesh) o.computeBoundingBox(); else o.geometry.computeBoundingBox();
      const local = o.isInstancedMesh ? o.boundingBox : o.geometry.boundingBox;
      const centre = local.clone().applyMatrix4(o.matrixWorld)
        .getCenter(new node.position.constructor()).project(m.camera);
      const x = rect.left + (centre.x + 1) / 2 * rect.width;
      const y = rect.top + (1 - centre.y) / 2 * rect.height;
      const top = doc.elementFromPoint(x, y);
      parts.push({
        name, x: Math.round(x), y: Math.round(y),
        inView: Math.abs(centre.x) <= 1 && Math.abs(centre.y) <= 1 && Math.abs(centre.z) <= 1,
        canvasOnTop: !!top && top.contains(canvas),
        top: top ? `${top.tagName} ${(top.innerText || "").slice(0, 30)}` : null,
      });
    });
  }
  return {canvas: [canvas.width, canvas.height], parts};
}"""


def test_the_3d_arm_is_in_view_and_not_covered(ui: Tab, api: Api) -> None:
    """The arm's parts project inside the viser camera's view, onto a drawn canvas, with
    nothing of viser's own over them: its control panel and its notices (the
    software-WebGL warning SwiftShader causes here) are hidden by the page the
    dashboard serves (``app.viewer.client.FRAME_HEAD``), not closed by the test."""
    sid = api.session(api.patient()["id"])
    login(ui)
    open_live(ui, sid)
    arm_nodes(ui)
    ui.page.wait_for_timeout(500)  # the panel and notices would be drawn by now
    got = in_viewer(ui, ARM_ON_SCREEN, "/arm/")
    assert got["canvas"][0] > 0 and got["canvas"][1] > 0, got
    assert got["parts"], f"no mesh under /arm/: {got}"
    hidden = [p for p in got["parts"] if not (p["inView"] and p["canvasOnTop"])]
    assert not hidden, f"parts of the arm out of view or covered: {hidden}"


def test_the_3d_view_is_a_cross_origin_frame_in_its_own_process(ui: Tab, api: Api) -> None:
    """The view comes from its own origin (``app.viewer.listener``) with
    ``Origin-Agent-Cluster: ?1``, which puts it in a renderer process of its own, so its
    rendering never holds up STOP (issue 10; figures in ``static/js/viewer.js``): the
    page cannot read the frame's document, the frame's document was answered with the
    header, and the browser runs the frame out of process (a DevTools ``iframe``
    target; without the header this headless Chromium keeps it in the page's process)."""
    sid = api.session(api.patient()["id"])
    login(ui)
    page_docs = []
    ui.context.on(
        "response",
        lambda r: page_docs.append(r) if r.request.resource_type == "document" else None,
    )
    open_live(ui, sid)
    arm_nodes(ui)
    src = viewer_iframe(ui).get_attribute("src") or ""
    assert src.startswith(f"{ui.server.viewer_origin}/viser/?websocket="), src
    assert ui.server.viewer_origin != ui.server.origin
    seen = ui.page.evaluate(
        """() => {
      const f = document.querySelector("#viewer-box iframe#viewer");
      let href;
      try { href = f.contentWindow.location.href; } catch (e) { href = "blocked"; }
      return {doc: f.contentDocument === null, href};
    }"""
    )
    assert seen == {"doc": True, "href": "blocked"}, seen
    assert in_viewer(ui, "(win) => win.origin") == ui.server.viewer_origin
    framed = [r for r in page_docs if r.url.startswith(f"{ui.server.viewer_origin}/viser/")]
    assert framed, [r.url for r in page_docs]
    assert framed[-1].headers.get("origin-agent-cluster") == "?1"
    browser = ui.context.browser
    assert browser is not None
    cdp = browser.new_browser_cdp_session()
    try:
        targets = cdp.send("Target.getTargets")["targetInfos"]
    finally:
        cdp.detach()
    oopif = [t["url"] for t in targets if t["type"] == "iframe"]
    assert any(u.startswith(f"{ui.server.viewer_origin}/viser/") for u in oopif), targets
    assert not ui.outside_urls(), ui.outside_urls()
