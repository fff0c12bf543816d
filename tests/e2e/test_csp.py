"""No Content-Security-Policy violation on the pages with the 3D view (issue 11).

viser's client compiles a WebAssembly module (its zstd decoder); the 3D view's own
origin allows that with ``'wasm-unsafe-eval'`` only (``app.server.headers.viser_csp``:
WebAssembly, never JavaScript ``eval``), and the dashboard's pages allow neither. Every
frame of the context, the cross-origin 3D view's included, reports each
``securitypolicyviolation`` event (an init script on the context, which Playwright runs
in every frame, calling a binding exposed to every frame); the console's messages that
name the Content Security Policy are kept too. Both must stay empty on the live page
with the 3D view and on an exercise's 3D preview.

**One known violation, not allowed** (``VISER_SORTER_EVAL``): viser's client bundles
the Gaussian-splat sorter, an Emscripten module whose embind glue builds functions
with ``Function(...)`` (JavaScript eval, not a WebAssembly compile) when it starts, on
every load. Allowing it would need ``'unsafe-eval'``, which the 3D view's origin never
gets; refused, the sorter is not there, and nothing exorehab draws uses splats. The
tests accept exactly that one (a ``script-src`` ``eval`` in the 3D view's frame) and
nothing else; :func:`test_not_even_the_known_violation` (strict xfail) fails the day a
viser release no longer raises it, so the exception is then removed.
"""

from __future__ import annotations

from typing import Any

import pytest

from .conftest import Api, Tab, arm_nodes, login, open_live, viewer_frame

pytestmark = pytest.mark.e2e

REPORT = """
document.addEventListener("securitypolicyviolation", (e) => {
  window.__exorehabCsp({
    directive: e.effectiveDirective || e.violatedDirective,
    blocked: e.blockedURI,
    source: e.sourceFile,
    line: e.lineNumber,
    sample: e.sample,
  });
}, true);
"""


def VISER_SORTER_EVAL(v: dict[str, Any]) -> bool:
    """viser's splat sorter's embind ``Function(...)``, refused (see the docstring)."""
    return (
        v.get("directive") == "script-src"
        and v.get("blocked") == "eval"
        and "/viser/" in str(v.get("frame"))
    )


def _sorter_eval_message(text: str) -> bool:
    """The console's words for ``VISER_SORTER_EVAL``: an eval refused by the 3D view's
    policy (the only one with ``'wasm-unsafe-eval'``)."""
    return "Evaluating a string as JavaScript" in text and "wasm-unsafe-eval" in text


SETTLE_MS = 1500  # after the arm is drawn: late scripts, workers and fetches have run


def _watch(tab: Tab) -> tuple[list[dict[str, Any]], list[str]]:
    """Start collecting CSP violations (every frame) and CSP console messages."""
    violations: list[dict[str, Any]] = []
    console: list[str] = []

    def report(source: dict[str, Any], violation: dict[str, Any]) -> None:
        frame = source.get("frame")
        violations.append({"frame": frame.url if frame is not None else "?", **violation})

    tab.context.expose_binding("__exorehabCsp", report)
    tab.context.add_init_script(REPORT)
    tab.page.on(
        "console",
        lambda m: console.append(m.text) if "Content Security Policy" in m.text else None,
    )
    return violations, console


def _assert_clean(
    tab: Tab, violations: list[dict[str, Any]], console: list[str], known: bool = True
) -> None:
    """No violation (but the known one when ``known``) once the 3D view is up."""
    arm_nodes(tab)  # the 3D view is up: viser's scripts, its worker and its decoder ran
    frame = viewer_frame(tab)
    assert frame.evaluate("() => typeof window.__exorehabCsp") == "function"  # watched
    tab.page.wait_for_timeout(SETTLE_MS)
    found = [v for v in violations if not (known and VISER_SORTER_EVAL(v))]
    assert not found, [{k: v for k, v in x.items() if k != "frame"} for x in found]
    assert not [m for m in console if not (known and _sorter_eval_message(m))], console
    # the refused eval is also an uncaught EvalError of the frame
    errors = [e for e in tab.page_errors if "Content Security Policy" in e]
    assert not [e for e in errors if not (known and _sorter_eval_message(e))], errors


def test_the_live_page_with_its_3d_view_raises_no_csp_violation(ui: Tab, api: Api) -> None:
    violations, console = _watch(ui)
    sid = api.session(api.patient()["id"])
    login(ui)
    open_live(ui, sid)
    _assert_clean(ui, violations, console)


def test_the_exercise_preview_raises_no_csp_violation(ui: Tab) -> None:
    violations, console = _watch(ui)
    login(ui)
    ui.goto("#/exercises/elbow-flexion")
    _assert_clean(ui, violations, console)


def test_the_watch_sees_a_violation(ui: Tab) -> None:
    """The watch itself works: an inline script, which the dashboard's policy refuses,
    is reported (so an empty list above means none happened)."""
    violations, console = _watch(ui)
    login(ui)
    ui.page.evaluate(
        """() => { const s = document.createElement("script");
        s.textContent = "window.__inline = 1"; document.body.append(s); }"""
    )
    ui.page.wait_for_timeout(500)
    assert any(v["directive"].startswith("script-src") for v in violations), violations
    assert any("Content Security Policy" in m for m in console), console


@pytest.mark.xfail(strict=True, reason="viser's splat sorter evals (VISER_SORTER_EVAL)")
def test_not_even_the_known_violation(ui: Tab) -> None:
    violations, console = _watch(ui)
    login(ui)
    ui.goto("#/exercises/elbow-flexion")
    _assert_clean(ui, violations, console, known=False)
