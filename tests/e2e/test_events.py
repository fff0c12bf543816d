"""A session's timeline in the browser: listed in words on the history page, the
printable report and the live view, and marked on the plots (uPlot plugin, plots.js).

A short session runs to completion on the simulated plant (``fast`` clock) so that it
has telemetry; its events are then added to the server's database through
``events.ingest``, as the runtime's journal adds them (with seq numbers far above any
the runtime gives, so the two never meet). Once the journal is wired, the session's own
events (start, complete) appear too: the checks look for ours, not for an exact list.
"""

from __future__ import annotations

import time
from datetime import datetime
from typing import Any

import pytest

from app.server import events
from app.server.db import make_engine, make_sessionmaker

from .conftest import ARTIFACTS, START_S, USERNAME, Api, Server, Tab, expect, login

pytestmark = pytest.mark.e2e

SEQ = 10**15  # far above the runtime journal's own numbers
FAULT = "the elbow moved at 117°/s, over its 90°/s limit"
PLOTS = 8  # 7 joints' error plots and the torques


def _completed(api: Api, sid: int, timeout_s: float = START_S + 120) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    s: dict[str, Any] = {}
    while time.monotonic() < deadline:
        s = api.ok("GET", f"/sessions/{sid}")
        if s["state"] in ("completed", "stopped", "faulted"):
            return s
        time.sleep(0.25)
    raise AssertionError(f"session {sid} did not end: {s}")


def _ingest(server: Server, sid: int, times: list[float], stamps: list[float]) -> None:
    (t0, t1, t2), (ts0, ts1, ts2) = times, stamps
    entry = {"v": 1, "session": sid, "user_id": None, "via": None}
    entries = [
        {**entry, "seq": SEQ + 1, "ts": ts0, "event": "fault", "state": "faulted",
         "from": "running", "reason": FAULT, "who": None, "session_t": t0},
        {**entry, "seq": SEQ + 2, "ts": ts1, "event": "rearm", "state": "armed",
         "from": "faulted", "reason": None, "who": USERNAME, "session_t": t1},
        {**entry, "seq": SEQ + 3, "ts": ts2, "event": "estop", "state": "stopped",
         "from": "running", "reason": "emergency stop pressed: torque off, latched until re-armed",
         "who": USERNAME, "via": "estop-listener", "session_t": t2},
    ]  # fmt: skip
    engine = make_engine(f"sqlite:///{server.data_dir / 'exorehab.db'}")
    try:
        with make_sessionmaker(engine)() as db:
            assert events.ingest(db, entries) == 3
            db.commit()
    finally:
        engine.dispose()


def _markers_everywhere(tab: Tab, root: str, at_least: int) -> None:
    """Every plot under ``root`` has drawn at least ``at_least`` event lines."""
    tab.page.wait_for_function(
        """([root, n, plots]) => {
            const shown = [...document.querySelectorAll(`${root} .uplot`)]
                .map((u) => Number(u.dataset.markers || 0));
            return shown.length === plots && shown.every((k) => k >= n);
        }""",
        arg=[root, at_least, PLOTS],
    )


def test_the_timeline_is_listed_and_marked_on_the_plots(ui: Tab, api: Api, server: Server) -> None:
    pid = api.patient()["id"]
    sid = api.session(pid, repetitions=1)
    api.ok("POST", f"/sessions/{sid}/start")
    ended = _completed(api, sid)
    r = api.get(f"/sessions/{sid}/telemetry?format=csv")
    assert r.status_code == 200, r.text
    ts = [float(line.split(",", 1)[0]) for line in r.text.splitlines()[1:] if line]
    span = max(ts) - min(ts)
    assert span > 1.0, span
    fractions = (0.25, 0.5, 0.75)
    times = [min(ts) + f * span for f in fractions]  # inside the plotted range
    # and, in wall time, while it ran (the timeline is in the order things happened)
    t_start = datetime.fromisoformat(ended["started_at"]).timestamp()
    t_end = datetime.fromisoformat(ended["ended_at"] or ended["started_at"]).timestamp()
    _ingest(server, sid, times, [t_start + f * (t_end - t_start) for f in fractions])

    got = api.ok("GET", f"/sessions/{sid}/events")["events"]
    assert [e["seq"] for e in got if e["seq"] and e["seq"] > SEQ] == [SEQ + 1, SEQ + 2, SEQ + 3]

    page = ui.page
    login(ui)
    ui.goto(f"#/history/{sid}")
    items = page.locator("ol.timeline li")
    expect(
        items.filter(has_text=f"{times[0]:.1f} s — Stopped by a safety fault: {FAULT}")
    ).to_have_count(1)
    expect(
        items.filter(has_text=f"{times[1]:.1f} s — Re-armed by {USERNAME}: holding still")
    ).to_have_count(1)
    expect(
        items.filter(has_text=f"{times[2]:.1f} s — Emergency stop pressed by {USERNAME}")
    ).to_have_count(1)
    lines = items.all_inner_texts()
    ours = [next(i for i, x in enumerate(lines) if x.startswith(f"{t:.1f} s")) for t in times]
    assert ours == sorted(ours), lines  # oldest first
    # the re-arm did not erase the fault: the summary counts both safety stops
    expect(page.locator(".summary")).to_contain_text("1 safety fault, 1 emergency stop")
    expect(page.locator(".summary")).to_contain_text(  # the last of them, kept
        "Last fault" + "emergency stop pressed: torque off, latched until re-armed"
    )
    _markers_everywhere(ui, "section.record", 3)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)  # for a look at the lines
    page.screenshot(path=str(ARTIFACTS / f"{ui.name}-history.png"), full_page=True)

    ui.goto(f"#/history/{sid}/report")
    expect(
        page.locator("article.report ol.timeline li").filter(has_text="Emergency stop pressed")
    ).to_have_count(1)
    _markers_everywhere(ui, "section.record", 3)

    ui.goto(f"#/sessions/{sid}")
    expect(
        page.locator("#session-events li").filter(has_text="Stopped by a safety fault")
    ).to_have_count(1)
    assert not ui.page_errors, ui.page_errors
