"""The session timeline in the UI, checked as files (and, where Node.js is installed, the
words it gives): every kind of event has words, every page that shows a session's
plots marks the events on them, and the printable report lists them.

In a browser: ``tests/e2e/test_events.py``.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import pytest

from app.server.models import EVENT_KINDS

from .conftest import STATIC

TIMELINE = STATIC / "js" / "timeline.js"


def _text(rel: str) -> str:
    return (STATIC / rel).read_text(encoding="utf-8")


@pytest.mark.parametrize("lang", ["en", "fr"])
def test_every_kind_of_event_has_words(lang):
    # the words are the catalogue's "live.event.<kind>" (timeline.js eventWords)
    catalogue = _text(f"js/lang/{lang}.js")
    kinds = set(re.findall(r'^\s+"live\.event\.(\w+)":', catalogue, re.M))
    assert set(EVENT_KINDS) <= kinds
    assert kinds - set(EVENT_KINDS) == {
        "by",
        "why",
        "seconds",
        "none",
        "failed",
    }  # the sentence's parts
    assert "live.event." in TIMELINE.read_text(encoding="utf-8")


@pytest.mark.parametrize(
    "page", ["js/pages/session_live.js", "js/record.js"], ids=["live view", "history and report"]
)
def test_the_plots_of_a_session_mark_its_events(page):
    text = _text(page)
    assert "timeline.js" in text
    # every plot of the page gets the marks: as many `marks` as band and line plots
    calls = [m.end() for m in re.finditer(r"\b(?:bandOptions|linesOptions)\(\{", text)]
    assert len(calls) >= 2
    # each call's options object, to its closing "})" (a title may call a function)
    bodies = [text[i : text.index("})", i)] for i in calls]
    assert all(re.search(r"\bmarks\b", b) for b in bodies), bodies


def test_the_plot_options_take_the_marker_plugin():
    text = _text("js/plots.js")
    assert re.search(r"export function markerPlugin\(marks\)", text)
    assert text.count("plugins: plugins(marks)") == 2  # bandOptions and linesOptions
    assert "hooks" in text and "draw:" in text and "u.root.dataset.markers" in text


@pytest.mark.parametrize("page", ["js/pages/history_session.js", "js/pages/report.js"])
def test_history_and_report_list_the_events(page):
    text = _text(page)
    assert "timelineList(events)" in text
    assert "recordPlots(plots, telemetry, {" in text and "events })" in text


NODE_SCRIPT = """
globalThis.window = globalThis;
globalThis.localStorage = { getItem: () => null, setItem() {}, removeItem() {} };
globalThis.sessionStorage = globalThis.localStorage;
const t = await import(process.argv[1]);
const cases = JSON.parse(process.argv[2]);
console.log(JSON.stringify({
  lines: cases.map((e) => t.eventLine(e)),
  marks: t.eventMarks(cases),
  summary: t.safetySummary(cases),
}));
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="Node.js is not installed")
def test_the_words_a_clinician_reads():
    events = [
        {"kind": "start", "who": "alice", "reason": None, "session_t": 0.0},
        {"kind": "fault", "who": None, "reason": "the elbow moved at 117°/s", "session_t": 3.84},
        {"kind": "rearm", "who": "alice", "reason": None, "session_t": 7.6},
        {"kind": "estop", "who": "bob", "session_t": 12.34,
         "reason": "emergency stop pressed: torque off, latched until re-armed"},
        {"kind": "abort", "who": None, "session_t": None, "at": "2026-01-02T03:04:05Z",
         "reason": "the server stopped while the session was running"},
    ]  # fmt: skip
    out = subprocess.run(
        ["node", "--input-type=module", "-e", NODE_SCRIPT, TIMELINE.as_uri(), json.dumps(events)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    got = json.loads(out.stdout)
    assert got["lines"][:4] == [
        "0.0 s — Started by alice",
        "3.8 s — Stopped by a safety fault: the elbow moved at 117°/s",
        "7.6 s — Re-armed by alice: holding still, ready to start",
        "12.3 s — Emergency stop pressed by bob: torque off",
    ]
    # no session time: the time of day instead
    assert got["lines"][4].endswith(" — Aborted: the server stopped while the session was running")
    assert not got["lines"][4].startswith("—")
    assert [(m["t"], m["safety"]) for m in got["marks"]] == [
        (0.0, False),
        (3.84, True),
        (7.6, False),
        (12.34, True),
    ]
    assert got["summary"] == "1 safety fault, 1 emergency stop, 1 abort"
