"""``exorehab bench --only browser``: STOP click → server receipt in headless Chromium.

A real ``exorehab serve`` on 127.0.0.1 (:func:`app.bench_runtime.launch_serve`: its own
data directory, free ports, the simulated arm, a realtime passive session) is opened in
Debian's headless Chromium (software WebGL, SwiftShader) on the session's live page, the
3D view rendering the moving arm and the plots streaming. The bench clicks STOP with the
mouse (``page.mouse.click`` at the button's centre, no actionability wait) and measures,
for each click, the time from the click being sent (``time.time()`` before the call) to
the runtime's e-stop listener receiving the request (``received_unix_ms`` of its answer,
``app/runtime/estop.py``; read from the response through DevTools, not the page). Same
machine, same wall clock. The first click of a round stops a running session; the next
ones (``clicks``, spaced 0.2–0.5 s) press STOP on the stopped, latched session while the
view still renders; then the session is re-armed and started again through the API.

Where the time goes, per click (``stages_ms``, p50/p99/max): ``to_handler`` (the click
sent → the page's first listener of the pressing event: DevTools, the browser process,
the renderer's queue), of which ``input_queue`` (the event's own timestamp → that
listener: how long the page's main thread made it wait), ``handler_to_fetch`` (→ the
STOP request handed to ``fetch``) and ``fetch_to_receipt`` (→ the listener's receipt:
the browser's network stack and the runtime). Page times are ``performance.timeOrigin +
performance.now()`` (the page's wall clock, high resolution). ``long_frames`` lists the
page's long animation frames (Chromium's ``long-animation-frame`` entries, ≥ 50 ms) that
overlap a click's wait, with the scripts that ran in them: the evidence of what held a
STOP up. ``load`` gives ``os.getloadavg()`` before and after each case (the machine is
shared); every figure is read with it.

Cases (each its own browser, the headless shell's defaults: no flags, no site
isolation): ``view_isolated`` (the 3D view as served: from its own origin, the viewer
listener on another port, with ``Origin-Agent-Cluster: ?1``, so Chromium gives it its
own renderer process), ``view_in_process`` (the same frame with that header removed from
the frame's document by the bench, :func:`_control_view`: a same-site frame then shares
the page's renderer process and main thread, as the same-origin ``/viser/`` frame did
before) and ``no_view`` (``/viser/`` blocked). No Playwright route: one pauses every
request of the page, the STOP too, until the driver lets it go (that was ~10 ms of the
earlier ``no_view`` figure, the only case with a route). Each case also reports the
page's worst main-thread gap (a 10 ms timer in the top frame), whether the frame ran in
a renderer process of its own (an ``iframe`` target of the browser's DevTools protocol:
an out-of-process frame; ``window.originAgentCluster`` says nothing here, it is true by
default in this Chromium) and whether the arm was in its scene at the end.

``--static-dir DIR`` serves another copy of the dashboard's files (``EXOREHAB_STATIC_DIR``):
how the alternatives were measured, each a variant of ``static/`` beside the
shipped one. The figures and the choice: README, "STOP in the browser".

Network only to 127.0.0.1; every wait is bounded. Needs the playwright wheel and
Chromium (``EXOREHAB_CHROMIUM`` or Debian's ``chromium-headless-shell``); never
``playwright install``. Run: ``exorehab bench --only browser --json`` (20 rounds × 5
clicks per case), or ``python -m app.bench_browser --rounds 10 --clicks 10 --cases
view_isolated,no_view``.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np

from .bench_runtime import launch_serve

__all__ = ["CASES", "bench_browser"]

PASSWORD = "bench browser password, long enough"
USER = "bench"  # launch_serve's admin
CHROMIUM_PATHS = (
    "/usr/lib/chromium/chromium-headless-shell",
    "/usr/bin/chromium-headless-shell",
    "/usr/bin/chromium",
)
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]
CASES: dict[str, dict[str, Any]] = {
    "view_isolated": {"view": True, "agent_cluster": True},
    "view_in_process": {"view": True, "agent_cluster": False},
    "no_view": {"view": False},
}
ARM_SHOWN = """() => !!(window.__viserMutable
  && Object.keys(window.__viserMutable.nodeRefFromName)
    .some((n) => n.startsWith("/arm/") && window.__viserMutable.nodeRefFromName[n]))"""
RECEIPT_WAIT_S = 60.0  # [s] a click the server never receives counts as this, and is flagged
START_WAIT_S = 120.0
LONG_FRAME_MS = 50

# The top frame's probe: main-thread gaps (a 10 ms timer), the pressing events on STOP
# (a capture listener on window runs before the button's own), the STOP requests handed
# to fetch (a wrapper), and the long animation frames with their scripts.
PAGE_PROBE = r"""
if (window.top === window) {
  const clock = () => performance.timeOrigin + performance.now();
  const probe = { max: 0, over100: 0, presses: [], fetches: [], frames: [] };
  window.__probe = probe;
  let last = performance.now();
  setInterval(() => {
    const now = performance.now(), gap = now - last;
    last = now;
    if (gap > probe.max) probe.max = gap;
    if (gap > 100) probe.over100 += 1;
  }, 10);
  for (const type of ["pointerdown", "mousedown", "click"]) {
    addEventListener(type, (e) => {
      if (!e.target || e.target.id !== "estop") return;
      probe.presses.push({ type, at: clock(), event: performance.timeOrigin + e.timeStamp });
    }, true);
  }
  const fetch0 = window.fetch;
  window.fetch = function (input, init) {
    const url = String(input && input.url ? input.url : input);
    if (/\/estop\/?[0-9]*\/?$/.test(url) && init && init.method === "POST")
      probe.fetches.push({ at: clock(), url });
    return fetch0.apply(this, arguments);
  };
  const beacon0 = navigator.sendBeacon && navigator.sendBeacon.bind(navigator);
  if (beacon0) navigator.sendBeacon = function (url, data) {
    if (/\/estop\/?[0-9]*\/?$/.test(String(url)))
      probe.fetches.push({ at: clock(), url: String(url) });
    return beacon0(url, data);
  };
  try {
    new PerformanceObserver((list) => {
      for (const e of list.getEntries()) {
        if (probe.frames.length > 5000) probe.frames.shift();
        probe.frames.push({
          start: performance.timeOrigin + e.startTime, dur: e.duration,
          render: e.renderStart ? e.startTime + e.duration - e.renderStart : 0,
          scripts: (e.scripts || []).map((s) => ({
            dur: s.duration, invoker: s.invoker, fn: s.sourceFunctionName,
            src: String(s.sourceURL || "").replace(/^.*\//, "") + ":" + s.sourceCharPosition,
          })),
        });
      }
    }).observe({ type: "long-animation-frame", buffered: true });
  } catch (e) { /* no long-animation-frame entries in this browser */ }
}
"""


# -- the server -----------------------------------------------------------------------


class _Server:
    """``exorehab serve`` (:func:`launch_serve`), signed in, with one patient."""

    def __init__(self, data: Path, static_dir: str | None = None) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_")}
        env.update(EXOREHAB_DATA_DIR=str(data), EXOREHAB_ENV="development")
        if static_dir:
            env["EXOREHAB_STATIC_DIR"] = str(Path(static_dir).resolve())
        self.data = data
        self.proc: subprocess.Popen[bytes] | None = None
        self.proc, port, self.log = launch_serve(data, env, PASSWORD, 90.0)
        self.base = f"http://127.0.0.1:{port}"
        tok = httpx.post(
            f"{self.base}/api/v1/auth/token",
            data={"username": USER, "password": PASSWORD},
            timeout=30,
        )
        tok.raise_for_status()
        self.client = httpx.Client(
            base_url=f"{self.base}/api/v1",
            headers={"Authorization": f"Bearer {tok.json()['access_token']}"},
            timeout=120,
        )
        self.patient = self.ok(
            "POST",
            "/patients",
            json={
                "code": "BENCH-BROWSER",
                "height_m": 1.75,
                "mass_kg": 75,
                "arm_side": "right",
                "mas_level": 0,
            },
        )["id"]

    def ok(self, method: str, path: str, **kw: Any) -> Any:
        r = self.client.request(method, path, **kw)
        if not r.is_success:
            raise RuntimeError(f"{method} {path}: {r.status_code} {r.text[:200]}")
        return r.json()

    def session(self) -> int:
        body = {
            "patient_id": self.patient,
            "mode": "passive",
            "clock": "realtime",
            "exercises": [{"exercise_id": "elbow-flexion", "repetitions": 100}],
        }
        return int(self.ok("POST", "/sessions", json=body)["id"])

    def close(self) -> None:
        self.client.close()
        if self.proc is not None:
            self.proc.send_signal(signal.SIGTERM)  # by its PID: only the process we started
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self.log.close()


# -- the browser ----------------------------------------------------------------------


def _chromium() -> str:
    explicit = os.environ.get("EXOREHAB_CHROMIUM")
    for path in [explicit] if explicit else CHROMIUM_PATHS:
        if path and os.access(path, os.X_OK):
            return path
    raise SystemExit(
        "exorehab bench --only browser needs headless Chromium: "
        "`apt-get install chromium-headless-shell` (or EXOREHAB_CHROMIUM=/path)"
    )


def _is_viser_page(url: str) -> bool:
    return urlsplit(url).path == "/viser/"


def _is_estop_post(response: Any) -> bool:
    return response.request.method == "POST" and "/estop/" in urlsplit(response.url).path


def _viewer_frame(page: Any) -> Any:
    return next((f for f in page.frames if _is_viser_page(f.url)), None)


def _out_of_process_frames(browser: Any) -> int:
    """The 3D view's frames that are out-of-process (DevTools ``iframe`` targets)."""
    cdp = browser.new_browser_cdp_session()
    try:
        targets = cdp.send("Target.getTargets")["targetInfos"]
    finally:
        cdp.detach()
    return sum(1 for t in targets if t["type"] == "iframe" and _is_viser_page(t["url"]))


def _b64(text: str) -> str:
    return base64.b64encode(text.encode()).decode()


def _control_view(context: Any, page: Any, view: bool) -> Any:
    """``no_view``: the 3D view's page is blocked; ``view_in_process``: its answers lose
    ``Origin-Agent-Cluster``. DevTools' Fetch domain paused on ``/viser/`` only: a
    Playwright route would pause *every* request of the page (the STOP too) until the
    driver lets it go (~10 ms each: measured, it was half of ``no_view``'s figure)."""
    cdp = context.new_cdp_session(page)
    stage = "Response" if view else "Request"

    def paused(event: dict[str, Any]) -> None:
        rid = event["requestId"]
        if not view:
            cdp.send("Fetch.failRequest", {"requestId": rid, "errorReason": "BlockedByClient"})
            return
        headers = [
            h
            for h in event.get("responseHeaders") or []
            if h["name"].lower() != "origin-agent-cluster"
        ]
        body = cdp.send("Fetch.getResponseBody", {"requestId": rid})
        data = body["body"] if body.get("base64Encoded") else _b64(body["body"])
        cdp.send(  # a new answer: continueResponse's headers do not change the process
            "Fetch.fulfillRequest",
            {
                "requestId": rid,
                "responseCode": event.get("responseStatusCode", 200),
                "responseHeaders": headers,
                "body": data,
            },
        )

    cdp.on("Fetch.requestPaused", paused)
    cdp.send("Fetch.enable", {"patterns": [{"urlPattern": "*/viser/*", "requestStage": stage}]})
    return cdp


def _wait_state(page: Any, want: str, timeout_s: float) -> None:
    page.wait_for_function(
        "(s) => s.split('|').includes((document.getElementById('session-state') || {})"
        ".textContent)",
        arg=want,
        timeout=timeout_s * 1e3,
        polling=100,
    )


def _pct(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    a = np.asarray(values)
    return {
        "p50": round(float(np.percentile(a, 50)), 1),
        "p99": round(float(np.percentile(a, 99)), 1),
        "max": round(float(a.max()), 1),
        "n": len(values),
    }


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


class _Click:
    """One click's times (unix ms): sent, the first pressing event on STOP (its own
    timestamp and its listener's), the STOP request handed to fetch, received."""

    def __init__(self, sent: float) -> None:
        self.sent = sent
        self.received: float | None = None
        self.via = ""
        self.press: dict[str, Any] | None = None
        self.fetch: float | None = None
        self.timing: dict[str, float] = {}  # the request's, from DevTools (Playwright)


def _attribute(clicks: list[_Click], probe: dict[str, Any]) -> None:
    """Give each click its STOP request (the first handed to fetch after the click was
    sent: the bench alone presses STOP) and the pressing event that sent it (the last
    one on STOP before that request: ``pointerdown``, ``mousedown`` or ``click``)."""
    fetches = [float(f["at"]) for f in probe["fetches"]]
    presses = probe["presses"]
    for c in clicks:
        c.fetch = next((f for f in fetches if f >= c.sent - 1), None)
        if c.fetch is None:
            continue
        fetches = [f for f in fetches if f > (c.received or c.fetch)]  # a fallback's too
        mine = [p for p in presses if c.sent - 1 <= p["at"] <= c.fetch + 0.001]
        c.press = mine[-1] if mine else None


def _stages(clicks: list[_Click]) -> dict[str, Any]:
    def stage(f: Callable[[_Click, dict[str, Any], float], float]) -> dict[str, float]:
        return _pct([f(c, c.press, c.fetch) for c in clicks if c.press and c.fetch])

    return {
        "to_handler": stage(lambda c, p, f: float(p["at"]) - c.sent),
        "input_queue": stage(lambda c, p, f: float(p["at"]) - float(p["event"])),
        "handler_to_fetch": stage(lambda c, p, f: f - float(p["at"])),
        "fetch_to_receipt": stage(lambda c, p, f: (c.received or f) - f),
        # of which: → the network stack has it (DevTools' startTime, unix ms) …
        "fetch_to_network": stage(lambda c, p, f: c.timing.get("startTime", f) - f),
        # … → its bytes are sent (requestStart: after a connect, if a new one) …
        "network_to_sent": stage(lambda c, p, f: max(0.0, c.timing.get("requestStart", 0.0))),
        # … → the runtime's handler has parsed it (received_unix_ms)
        "sent_to_receipt": stage(
            lambda c, p, f: (
                (c.received or f)
                - c.timing.get("startTime", f)
                - max(0.0, c.timing.get("requestStart", 0.0))
            )
        ),
        # the answer's last byte in the browser (DevTools' responseEnd) after the receipt
        "receipt_to_answer": stage(
            lambda c, p, f: (
                c.timing.get("startTime", f) + c.timing.get("responseEnd", 0.0) - (c.received or f)
            )
        ),
        "new_connections": sum(c.timing.get("connectStart", -1) >= 0 for c in clicks),
        "pressed_on": sorted({c.press["type"] for c in clicks if c.press}),
    }


def _what(script: dict[str, Any]) -> str:
    return f"{script['invoker']} {script['fn'] or ''} {script['src']}".strip()


def _long_frames(clicks: list[_Click], frames: list[dict[str, Any]]) -> dict[str, Any]:
    """The page's long animation frames: the scripts that ran in them (all frames of the
    case, by total time) and, for the 5 slowest clicks, each one's times and the frames
    overlapping its wait (sent → receipt)."""
    scripts: dict[str, list[float]] = {}
    for f in frames:
        for sc in f["scripts"]:
            scripts.setdefault(_what(sc), []).append(float(sc["dur"]))
    top = sorted(scripts.items(), key=lambda kv: -sum(kv[1]))[:8]

    def at(c: _Click, t: float | None) -> float | None:
        return None if t is None else round(t - c.sent, 1)

    slowest = []
    for c in sorted(clicks, key=lambda c: c.sent - (c.received or c.sent))[:5]:
        end = c.received or c.sent
        hit = [f for f in frames if f["start"] < end and f["start"] + f["dur"] > c.sent]
        slowest.append(
            {
                "click_ms": round(end - c.sent, 1),
                "event_at_ms": at(c, float(c.press["event"]) if c.press else None),
                "handler_at_ms": at(c, float(c.press["at"]) if c.press else None),
                "fetch_at_ms": at(c, c.fetch),
                "network_at_ms": at(c, c.timing.get("startTime")),
                "frames": [
                    {
                        "at_ms": round(f["start"] - c.sent, 1),
                        "dur_ms": round(f["dur"], 1),
                        "render_ms": round(f["render"], 1),
                        "scripts": [
                            {"ms": round(sc["dur"], 1), "what": _what(sc)}
                            for sc in sorted(f["scripts"], key=lambda sc: -sc["dur"])[:3]
                        ],
                    }
                    for f in hit
                ],
            }
        )
    return {
        "n": len(frames),
        "scripts_by_total_ms": [
            {"what": w, "n": len(v), "total_ms": round(sum(v)), "max_ms": round(max(v), 1)}
            for w, v in top
        ],
        "slowest_clicks": slowest,
    }


def _case(
    pw: Any, server: _Server, name: str, rounds: int, clicks: int, log: Callable[[str], None]
) -> dict[str, Any]:
    cfg = CASES[name]
    load_before = _load()
    browser = pw.chromium.launch(executable_path=_chromium(), args=CHROMIUM_ARGS, timeout=60_000)
    record: list[_Click] = []
    answered: list[str] = []
    not_running = 0
    frames: list[dict[str, Any]] = []
    try:
        context = browser.new_context(viewport={"width": 1280, "height": 800})
        context.set_default_timeout(30_000)
        context.add_init_script(PAGE_PROBE)
        page = context.new_page()
        if not (cfg["view"] and cfg["agent_cluster"]):
            _control_view(context, page, cfg["view"])
        page.goto(f"{server.base}/#/login")
        page.get_by_label("Username", exact=True).fill(USER)
        page.get_by_label("Password", exact=True).fill(PASSWORD)
        page.get_by_role("button", name="Sign in", exact=True).click()
        page.get_by_role("button", name="Sign out", exact=True).wait_for()
        sid = server.session()
        page.goto(f"{server.base}/#/sessions/{sid}")
        page.locator("#session-state").wait_for()
        if cfg["view"]:
            page.locator("#viewer-box iframe#viewer").wait_for(state="attached")
        for r in range(rounds):
            state = server.ok("GET", f"/sessions/{sid}")["state"]
            if state in ("stopped", "faulted", "aborted"):
                server.ok("POST", f"/sessions/{sid}/rearm")
            server.ok("POST", f"/sessions/{sid}/start")
            try:
                _wait_state(page, "running|faulted", START_WAIT_S)
            except Exception:
                shown = page.locator("#session-state").text_content()
                api = server.ok("GET", f"/sessions/{sid}")
                raise RuntimeError(f"not running: page {shown!r}, API {api}") from None
            page.wait_for_timeout(1500)  # frames stream, the arm moves
            if server.ok("GET", f"/sessions/{sid}")["state"] != "running":
                not_running += 1  # realtime on a loaded VM: clicked all the same
            b = page.locator("#estop").bounding_box()
            assert b is not None, "STOP is not displayed"
            x, y = b["x"] + b["width"] / 2, b["y"] + b["height"] / 2
            this_round: list[_Click] = []
            for k in range(clicks):
                click = _Click(time.time() * 1e3)
                try:
                    # DevTools' network events: nothing runs in the page to watch for it
                    with page.expect_response(_is_estop_post, timeout=RECEIPT_WAIT_S * 1e3) as got:
                        page.mouse.click(x, y)
                    body = got.value.json()
                    got.value.finished()  # the timing's responseEnd
                    if isinstance(body, dict) and "received_unix_ms" in body:
                        click.received, click.via = float(body["received_unix_ms"]), "listener"
                        click.timing = dict(got.value.request.timing)  # after finished()
                    else:  # the dashboard's endpoint (a fallback): its answer, an upper bound
                        click.received, click.via = time.time() * 1e3, "dashboard"
                except Exception:
                    click.via = "never"
                this_round.append(click)
                if k + 1 < clicks:
                    time.sleep(random.uniform(0.2, 0.5))
            _wait_state(page, "stopped|faulted", 30)
            answered.append(server.ok("GET", f"/sessions/{sid}")["state"])
            record += this_round
            ms = [round(c.received - c.sent) if c.received else None for c in this_round]
            log(f"  {name} round {r + 1}/{rounds}: {ms} ms (load {_load()[0]})")
        probe = page.evaluate("() => window.__probe")
        frames = probe["frames"]
        _attribute(record, probe)
        frame = _viewer_frame(page)
        arm = bool(frame.evaluate(ARM_SHOWN)) if frame is not None else None
        own_process = _out_of_process_frames(browser) > 0 if frame is not None else None
        context.close()
    finally:
        browser.close()
    latencies = [
        (c.received - c.sent) if c.received is not None else RECEIPT_WAIT_S * 1e3 for c in record
    ]
    return {
        "click_to_receipt_ms": _pct(latencies),
        "never_received": sum(c.via == "never" for c in record),
        "received_via": {v: sum(c.via == v for c in record) for v in ("listener", "dashboard")},
        "stages_ms": _stages(record),
        "main_thread_max_gap_ms": round(float(probe["max"]), 1),
        "main_thread_gaps_over_100ms": int(probe["over100"]),
        "long_frames": _long_frames(record, frames),
        "stopped_after_each_round": all(s == "stopped" for s in answered),
        "rounds_not_running_at_click": not_running,
        "frame_own_process": own_process,
        "arm_shown": arm,
        "load": {"before": load_before, "after": _load()},
    }


def bench_browser(
    rounds: int = 20,
    clicks: int = 5,
    cases: list[str] | None = None,
    progress: bool = True,
    static_dir: str | None = None,
) -> dict[str, Any]:
    """Click → receipt figures per case (see the module's docstring)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise SystemExit(
            "exorehab bench --only browser needs the playwright wheel "
            "(`pip install -e '.[dev]'`; never `playwright install`)"
        ) from None
    names = cases or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise SystemExit(f"bench browser: unknown case(s) {unknown}; choose from {list(CASES)}")

    def log(msg: str) -> None:
        if progress:
            print(msg, file=sys.stderr, flush=True)

    out: dict[str, Any] = {
        "rounds": rounds,
        "clicks_per_round": clicks,
        "cpus": os.cpu_count(),
        "load": {"before": _load()},
    }
    if static_dir:
        out["static_dir"] = str(static_dir)
    with tempfile.TemporaryDirectory(prefix="bench_browser_") as tmp:
        server = _Server(Path(tmp), static_dir)
        try:
            with sync_playwright() as pw:
                for name in names:
                    out[name] = _case(pw, server, name, rounds, clicks, log)
        finally:
            server.close()
    out["load"]["after"] = _load()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.bench_browser", description=__doc__)
    p.add_argument("--rounds", type=int, default=20)
    p.add_argument("--clicks", type=int, default=5)
    p.add_argument("--cases", default="", help=f"comma-separated, of {', '.join(CASES)}")
    p.add_argument("--static-dir", default="", help="serve this copy of static/ instead")
    args = p.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c] or None
    result = bench_browser(args.rounds, args.clicks, cases, static_dir=args.static_dir or None)
    print(json.dumps({"browser": result}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
