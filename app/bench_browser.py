"""``exorehab bench --only browser``: STOP click → server receipt in headless Chromium.

A real dashboard on 127.0.0.1 (its own data directory, a free port, the simulated arm,
a realtime passive session) is opened in Debian's headless Chromium (software WebGL,
SwiftShader) on the session's live page, the 3D view rendering the moving arm. The
bench clicks STOP with the mouse (``page.mouse.click`` at the button's centre, no
actionability wait) and measures, for each click, the time from the click being sent
to the server receiving the e-stop request:

- ``received_unix_ms`` from the e-stop answer when the server gives it (the runtime's
  own listener, issue 10); otherwise the receipt time logged by a small ASGI middleware
  wrapped around the app in the bench's server process (:func:`_serve`), the moment
  uvicorn hands the request to the app. Same machine, same wall clock.
- the first click of a round stops a running session; the next ones (``clicks``, spaced
  0.2–0.5 s) press STOP on the stopped, latched session while the view still renders;
  then the session is re-armed and started again through the API.

Cases (each its own browser, the headless shell's defaults: no flags, no site
isolation): ``view_isolated`` (the 3D view as served: from its own origin, the viewer
listener on another port, with ``Origin-Agent-Cluster: ?1``, so Chromium gives it its
own renderer process), ``view_in_process`` (the same frame with that header removed by
the bench's server, :class:`_NoAgentCluster`: a same-site frame then shares the page's
renderer process and main thread, as the same-origin ``/viser/`` frame did before) and
``no_view`` (``/viser/`` blocked). Each case reports ``click_to_receipt_ms``
(p50/p99/max, n), the page's worst main-thread gap (a 10 ms timer in the top frame),
whether the frame ran in a renderer process of its own (an ``iframe`` target of the
browser's DevTools protocol: an out-of-process frame; ``window.originAgentCluster`` says
nothing here, it is true by default in this Chromium) and whether the arm was in its
scene at the end.

Network only to 127.0.0.1; every wait is bounded. Needs the playwright wheel and
Chromium (``EXOREHAB_CHROMIUM`` or Debian's ``chromium-headless-shell``); never
``playwright install``. Run: ``exorehab bench --only browser --json``, or
``python -m app.bench_browser --rounds 10 --clicks 5 --cases view_isolated,no_view``.
Figures: ``static/js/viewer.js``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable, MutableMapping
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np

__all__ = ["CASES", "bench_browser"]

CLI = [sys.executable, "-m", "app.cli"]
STDIN = ["--password-stdin"]
SERVE = [sys.executable, "-m", "app.bench_browser", "--serve"]
PASSWORD = "bench browser password, long enough"
USER = "bench-browser"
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
    "view_isolated": {"view": True, "args": [], "agent_cluster": True},
    "view_in_process": {"view": True, "args": [], "agent_cluster": False},
    "no_view": {"view": False, "args": []},
}
ARM_SHOWN = """() => !!(window.__viserMutable
  && Object.keys(window.__viserMutable.nodeRefFromName)
    .some((n) => n.startsWith("/arm/") && window.__viserMutable.nodeRefFromName[n]))"""
NO_AGENT_CLUSTER = "no-agent-cluster"  # in the data directory: _NoAgentCluster's flag
LOG_COPY = Path(os.environ.get("EXOREHAB_ARTIFACTS") or "artifacts") / "bench_browser_server.log"
RECEIPT_WAIT_S = 60.0  # [s] a click the server never receives counts as this, and is flagged
START_WAIT_S = 120.0

# The top frame's main-thread gaps: a 10 ms timer; the longest gap between two ticks.
GAP_MONITOR = r"""
if (window.top === window) {
  window.__gaps = { max: 0, over100: 0 };
  let last = performance.now();
  setInterval(() => {
    const now = performance.now(), gap = now - last;
    last = now;
    if (gap > window.__gaps.max) window.__gaps.max = gap;
    if (gap > 100) window.__gaps.over100 += 1;
  }, 10);
}
// the e-stop listener's answers (received_unix_ms), read after the fact
window.__estopReceived = [];
const fetch0 = window.fetch;
window.fetch = function (input, init) {
  const p = fetch0.apply(this, arguments);
  const url = String(input && input.url ? input.url : input);
  if (/\/estop\/[0-9]+\/?$/.test(url)) {
    p.then((r) => r.clone().json())
      .then((b) => { if (b && typeof b.received_unix_ms === "number")
        window.__estopReceived.push(b.received_unix_ms); })
      .catch(() => {});
  }
  return p;
};
"""


# -- the server, with a receipt log ---------------------------------------------------

Scope = MutableMapping[str, Any]
ASGI = Callable[[Scope, Any, Any], Awaitable[None]]


class _Receipts:
    """ASGI middleware: appends ``<unix ms> <path>`` for every e-stop request, the
    moment the app is handed it."""

    def __init__(self, app: ASGI, path: Path) -> None:
        self.app, self.path = app, path

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] == "http" and str(scope.get("path", "")).endswith("/estop"):
            ms = time.time() * 1e3
            with open(self.path, "a") as f:
                f.write(f"{ms:.1f} {scope['path']}\n")
        await self.app(scope, receive, send)


class _NoAgentCluster:
    """ASGI middleware around the 3D view's app: while the file ``flag`` exists, its
    answers lose ``Origin-Agent-Cluster`` (the ``view_in_process`` case)."""

    def __init__(self, app: ASGI, flag: Path) -> None:
        self.app, self.flag = app, flag

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or not self.flag.exists():
            await self.app(scope, receive, send)
            return

        async def send_without(message: MutableMapping[str, Any]) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = [
                    (k, v)
                    for k, v in message.get("headers", [])
                    if k.lower() != b"origin-agent-cluster"
                ]
            await send(message)

        await self.app(scope, receive, send_without)


def _serve(port: int, receipts: Path) -> None:
    """``exorehab serve``, wrapped in :class:`_Receipts` (run in the bench's child)."""
    import uvicorn

    from .server import migrate
    from .server.app import create_app
    from .server.logs import configure_logging
    from .server.settings import Settings

    settings = Settings(host="127.0.0.1", port=port)
    migrate.upgrade(settings.database_url)
    configure_logging()
    app = create_app(settings)
    listener = app.state.viewer_listener  # the 3D view's origin (app.viewer.listener)
    listener.app = _NoAgentCluster(listener.app, receipts.parent / NO_AGENT_CLUSTER)
    uvicorn.run(
        _Receipts(app, receipts),
        host="127.0.0.1",
        port=port,
        workers=1,
        log_config=None,
        access_log=False,
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Server:
    def __init__(self, data: Path) -> None:
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_")}
        self.env.update(EXOREHAB_DATA_DIR=str(data), EXOREHAB_ENV="development")
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.receipts = data / "receipts.log"
        self.receipts.touch()
        subprocess.run(
            [*CLI, "admin", "create", "--username", USER, "--role", "therapist", *STDIN],
            input=PASSWORD.encode(),
            env=self.env,
            check=True,
            capture_output=True,
            timeout=120,
        )
        self.log = open(data / "server.log", "ab")  # noqa: SIM115 - the child's stdout
        self.proc = subprocess.Popen(
            [*SERVE, str(self.port), "--receipts", str(self.receipts)],
            env=self.env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 90
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{self.base}/readyz", timeout=1).status_code == 200:
                    break
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the bench's server did not start (log: {data}/server.log)")
            time.sleep(0.3)
        tok = httpx.post(
            f"{self.base}/api/v1/auth/token",
            data={"username": USER, "password": PASSWORD},
            timeout=30,
        )
        tok.raise_for_status()
        self.token = tok.json()["access_token"]
        self.client = httpx.Client(
            base_url=f"{self.base}/api/v1",
            headers={"Authorization": f"Bearer {self.token}"},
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

    def agent_cluster(self, on: bool) -> None:
        """The 3D view's answers with (default) or without ``Origin-Agent-Cluster``."""
        flag = self.receipts.parent / NO_AGENT_CLUSTER
        if on:
            flag.unlink(missing_ok=True)
        else:
            flag.touch()

    def receipts_ms(self) -> list[float]:
        return [float(line.split()[0]) for line in self.receipts.read_text().splitlines() if line]

    def close(self) -> None:
        self.client.close()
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


def _case(
    pw: Any, server: _Server, name: str, rounds: int, clicks: int, log: Callable[[str], None]
) -> dict[str, Any]:
    cfg = CASES[name]
    browser = pw.chromium.launch(
        executable_path=_chromium(), args=CHROMIUM_ARGS + cfg["args"], timeout=60_000
    )
    latencies: list[float] = []
    lost = 0
    answered: list[str] = []
    via = {"listener": 0, "dashboard": 0}
    faulted_before_click = 0
    try:
        context = browser.new_context(viewport={"width": 1280, "height": 800})
        context.set_default_timeout(30_000)
        if not cfg["view"]:
            context.route(_is_viser_page, lambda route: route.abort())
        server.agent_cluster(cfg.get("agent_cluster", True))
        context.add_init_script(GAP_MONITOR)
        page = context.new_page()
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
                faulted_before_click += 1  # realtime on a loaded VM: clicked all the same
            b = page.locator("#estop").bounding_box()
            assert b is not None, "STOP is not displayed"
            x, y = b["x"] + b["width"] / 2, b["y"] + b["height"] / 2
            for k in range(clicks):
                before = len(server.receipts_ms())
                before_listener = len(page.evaluate("() => window.__estopReceived"))
                t0 = time.time() * 1e3
                page.mouse.click(x, y)
                deadline = time.monotonic() + RECEIPT_WAIT_S
                got = None
                while time.monotonic() < deadline:
                    ms = server.receipts_ms()  # the dashboard's endpoint (the middleware)
                    if len(ms) > before:
                        got, via["dashboard"] = ms[before], via["dashboard"] + 1
                        break
                    heard = page.evaluate("() => window.__estopReceived")  # the listener
                    if len(heard) > before_listener:
                        got, via["listener"] = float(heard[before_listener]), via["listener"] + 1
                        break
                    time.sleep(0.01)
                if got is None:
                    lost += 1
                    latencies.append(RECEIPT_WAIT_S * 1e3)
                else:
                    latencies.append(got - t0)
                if k + 1 < clicks:
                    time.sleep(random.uniform(0.2, 0.5))
            _wait_state(page, "stopped|faulted", 30)
            answered.append(server.ok("GET", f"/sessions/{sid}")["state"])
            log(f"  {name} round {r + 1}/{rounds}: {[round(v) for v in latencies[-clicks:]]} ms")
        gaps = page.evaluate("() => window.__gaps")
        frame = _viewer_frame(page)
        arm = bool(frame.evaluate(ARM_SHOWN)) if frame is not None else None
        own_process = _out_of_process_frames(browser) > 0 if frame is not None else None
        context.close()
    finally:
        browser.close()
    return {
        "click_to_receipt_ms": _pct(latencies),
        "never_received": lost,
        "main_thread_max_gap_ms": round(float(gaps["max"]), 1),
        "main_thread_gaps_over_100ms": int(gaps["over100"]),
        "received_via": via,
        "stopped_after_each_round": all(s == "stopped" for s in answered),
        "rounds_not_running_at_click": faulted_before_click,
        "frame_own_process": own_process,
        "arm_shown": arm,
    }


def bench_browser(
    rounds: int = 10,
    clicks: int = 5,
    cases: list[str] | None = None,
    progress: bool = True,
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

    out: dict[str, Any] = {"rounds": rounds, "clicks_per_round": clicks}
    with tempfile.TemporaryDirectory(prefix="bench_browser_") as tmp:
        server = _Server(Path(tmp))
        try:
            with sync_playwright() as pw:
                for name in names:
                    out[name] = _case(pw, server, name, rounds, clicks, log)
        finally:
            server.close()
            with contextlib.suppress(OSError):  # kept for a look after a failed run
                LOG_COPY.parent.mkdir(parents=True, exist_ok=True)
                LOG_COPY.write_bytes((Path(tmp) / "server.log").read_bytes())
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.bench_browser", description=__doc__)
    p.add_argument("--rounds", type=int, default=10)
    p.add_argument("--clicks", type=int, default=5)
    p.add_argument("--cases", default="", help=f"comma-separated, of {', '.join(CASES)}")
    p.add_argument("--serve", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--receipts", default="", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.serve:
        _serve(args.serve, Path(args.receipts))
        return 0
    cases = [c for c in args.cases.split(",") if c] or None
    print(json.dumps({"browser": bench_browser(args.rounds, args.clicks, cases)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
