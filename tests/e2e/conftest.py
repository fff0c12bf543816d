"""End-to-end fixtures: a real ``exorehab serve``, headless Chromium, screenshots.

- ``server`` (one for the package): ``exorehab serve`` on a free 127.0.0.1 port (and
  its 3D view's own listener on another, ``EXOREHAB_VIEWER_PORT``) with its
  own temporary data directory (SQLite, ``env=development``) and a therapist created
  with ``exorehab admin create --role therapist``; ready when ``/readyz`` answers 200
  (within ``READY_S``); terminated by its PID after the last e2e test. Its log is kept
  in the artifacts. Each test's sessions are e-stopped at its end (``Api.close``).
- ``browser`` (one per module: launching costs time): Debian's headless Chromium driven
  by the playwright wheel (``executable_path``, never ``playwright install``).
- ``open_page(viewport)`` / ``ui`` (1280×800) / ``tablet`` (800×1280): a fresh context
  per test that records every request and WebSocket the page opens (``Tab.urls``), the
  console and page errors and failed loads, and saves a screenshot (and those lists)
  into the artifacts directory when the test fails (``pytest_runtest_makereport``).

The browser is looked for at ``$EXOREHAB_CHROMIUM``, then Debian's paths. Without it
(or without the playwright wheel) the tests skip saying how to install it, unless
``EXOREHAB_E2E_REQUIRED=1`` (set by ``.ci/run``): then they fail.

Artifacts go to ``$EXOREHAB_ARTIFACTS/e2e`` (default ``artifacts/e2e``, git-ignored).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn
from urllib.parse import urlsplit

import httpx
import pytest

if TYPE_CHECKING:
    from playwright.sync_api import Browser, BrowserContext, FloatRect, Page, Playwright

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("EXOREHAB_ARTIFACTS") or ROOT / "artifacts") / "e2e"
CHROMIUM_PATHS = (
    "/usr/lib/chromium/chromium-headless-shell",  # Debian's chromium-headless-shell
    "/usr/bin/chromium-headless-shell",
    "/usr/bin/chromium",  # Debian's full chromium
)
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]
INSTALL_HINT = (
    "the end-to-end tests need headless Chromium and the playwright wheel: "
    "`sudo apt-get install chromium-headless-shell` (Debian) and "
    "`.venv/bin/pip install -e '.[dev]'` (never `playwright install`); "
    "EXOREHAB_CHROMIUM=/path/to/chromium picks another build"
)
REQUIRED = os.environ.get("EXOREHAB_E2E_REQUIRED") == "1"
DESKTOP = (1280, 800)
TABLET = (800, 1280)
# Sessions run on the fast clock (the same 1 kHz loop, unpaced) with the most repetitions
# the API allows: 15 min of exercise, which an idle 2-core machine runs in tens of wall
# seconds, so a test always has a motion to stop (each is e-stopped at its end).
REPETITIONS = 100
READY_S = 60.0  # [s] for `exorehab serve` to answer /readyz
# Default Playwright timeout of every action and expectation: a bound, not a measure
# (how fast STOP is: exorehab bench --only browser). CI runs the suite beside a CPU hog;
# there a STOP click waited over 15 s for the page to be stable while software WebGL,
# the fast-clock loop and the hog shared the 2 cores.
TIMEOUT_MS = 60_000
USERNAME = "therapist-e2e"
PASSWORD = "a long enough therapist password"
_codes = itertools.count(1)


# -- what is missing -----------------------------------------------------------------


def _missing(reason: str) -> NoReturn:
    """Skip (a developer machine) or fail (CI: ``EXOREHAB_E2E_REQUIRED=1``)."""
    message = f"{reason}; {INSTALL_HINT}"
    if REQUIRED:
        pytest.fail(message, pytrace=False)
    pytest.skip(message)


def _what_is_missing() -> str | None:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright wheel is not installed"
    if chromium_path() is None:
        return (
            f"no Chromium at {os.environ.get('EXOREHAB_CHROMIUM') or ' or '.join(CHROMIUM_PATHS)}"
        )
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """On a machine without the browser, skip the e2e tests at once (no server started);
    with ``EXOREHAB_E2E_REQUIRED=1`` they run, and their fixtures fail."""
    reason = _what_is_missing()
    if reason is None or REQUIRED:
        return
    here = Path(__file__).resolve().parent
    for item in items:
        if here in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.skip(reason=f"{reason}; {INSTALL_HINT}"))


def chromium_path() -> str | None:
    explicit = os.environ.get("EXOREHAB_CHROMIUM")
    candidates = [explicit] if explicit else list(CHROMIUM_PATHS)
    for path in candidates:
        if path and os.access(path, os.X_OK):
            return path
    return None


# -- the server ----------------------------------------------------------------------


@dataclass
class Server:
    proc: subprocess.Popen[bytes]
    port: int
    data_dir: Path
    log: Path
    viewer_port: int = 0  # the 3D view's own origin (app.viewer.listener)
    estop_port: int = 0  # the control runtime's e-stop listener (app.runtime.estop)

    @property
    def origin(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def viewer_origin(self) -> str:
        return f"http://127.0.0.1:{self.viewer_port}"

    @property
    def host(self) -> str:
        return f"127.0.0.1:{self.port}"

    @property
    def api(self) -> str:
        return f"{self.origin}/api/v1"

    def log_tail(self, n: int = 3000) -> str:
        return self.log.read_text(errors="replace")[-n:]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env(data_dir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_")}
    env.update(EXOREHAB_DATA_DIR=str(data_dir), EXOREHAB_ENV="development")
    # the web watchdog (2 s by default) is tested where it is the subject
    # (tests/runtime/test_crash.py): a loaded CI run must not stop these sessions
    env["EXOREHAB_WEB_TIMEOUT_S"] = "10"
    env["EXOREHAB_HEARTBEAT_TIMEOUT_S"] = "5"  # the heartbeat's logic: tests/runtime
    return env


@pytest.fixture(scope="package")
def server() -> Iterator[Server]:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    data_dir = Path(tempfile.mkdtemp(prefix="e2e_exorehab_"))
    env = _env(data_dir)
    exe = [sys.executable, "-m", "app.cli"]
    create = ["admin", "create", "--username", USERNAME, "--role", "therapist", "--password-stdin"]
    made = subprocess.run(
        [*exe, *create],
        input=PASSWORD.encode() + b"\n",
        env=env,
        capture_output=True,
        timeout=60,
        cwd=ROOT,
    )
    assert made.returncode == 0, made.stderr.decode()
    port = _free_port()
    viewer_port, estop_port = _free_port(), _free_port()
    # bounded in practice: the kernel hands out ephemeral ports in turn
    while len({port, viewer_port, estop_port}) < 3:
        viewer_port, estop_port = _free_port(), _free_port()
    env["EXOREHAB_VIEWER_PORT"] = str(viewer_port)
    env["EXOREHAB_ESTOP_PORT"] = str(estop_port)
    log = ARTIFACTS / "server.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [*exe, "serve", "--host", "127.0.0.1", "--port", str(port)],
            env=env,
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    srv = Server(proc, port, data_dir, log, viewer_port, estop_port)
    try:
        deadline = time.monotonic() + READY_S
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{srv.origin}/readyz", timeout=1).status_code == 200:
                    break
            assert proc.poll() is None, "exorehab serve exited:\n" + srv.log_tail()
            assert time.monotonic() < deadline, (
                f"exorehab serve not ready within {READY_S:.0f} s:\n" + srv.log_tail()
            )
            time.sleep(0.2)
        yield srv
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)  # by its PID: only the process we started
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
        shutil.rmtree(data_dir, ignore_errors=True)


# -- the API, for seeding and checking -----------------------------------------------


CLIENT_LIMITS = httpx.Limits(keepalive_expiry=1.0)
"""The tests' HTTP clients drop an idle connection well before the server does
(uvicorn's keep-alive: 5 s; httpx's default expiry is also 5 s). At equal limits a
request can go out on a connection the server is closing, and is reset: a loaded CI
run saw httpx.ReadError, "Connection reset by peer", on a GET after the test had
spent seconds in the browser."""


class Api:
    """The server's HTTP API as the therapist (a token from ``/auth/token``)."""

    def __init__(self, server: Server) -> None:
        self.server = server
        r = httpx.post(
            f"{server.api}/auth/token",
            data={"username": USERNAME, "password": PASSWORD},
            timeout=30,
        )
        assert r.status_code == 200, r.text
        self.token: str = r.json()["access_token"]
        self.client = httpx.Client(
            base_url=server.api,
            headers={"Authorization": f"Bearer {self.token}"},
            timeout=90,
            limits=CLIENT_LIMITS,
        )
        self.started: list[int] = []

    def get(self, path: str, **kw: Any) -> httpx.Response:
        return self.client.get(path, **kw)

    def post(self, path: str, **kw: Any) -> httpx.Response:
        return self.client.post(path, **kw)

    def ok(self, method: str, path: str, **kw: Any) -> Any:
        r = self.client.request(method, path, **kw)
        assert r.is_success, f"{method} {path}: {r.status_code} {r.text}"
        return r.json()

    def patient(self, code: str | None = None) -> dict[str, Any]:
        code = code or new_code("API")
        return dict(self.ok("POST", "/patients", json=patient_body(code)))

    def session(self, patient_id: int, repetitions: int = REPETITIONS, clock: str = "fast") -> int:
        body = {
            "patient_id": patient_id,
            "mode": "passive",
            "exercises": [{"exercise_id": "elbow-flexion", "repetitions": repetitions}],
            "clock": clock,
        }
        sid = int(self.ok("POST", "/sessions", json=body)["id"])
        self.started.append(sid)  # e-stopped at the end of the test, whatever happened
        return sid

    def close(self) -> None:
        for sid in self.started:
            with contextlib.suppress(httpx.HTTPError):
                self.client.post(f"/sessions/{sid}/estop", timeout=30)
        self.client.close()


def new_code(prefix: str = "E2E") -> str:
    return f"{prefix}-{os.getpid() % 10000}-{next(_codes)}"


def patient_body(code: str) -> dict[str, Any]:
    return {"code": code, "height_m": 1.75, "mass_kg": 75, "arm_side": "right", "mas_level": 0}


@pytest.fixture
def api(server: Server) -> Iterator[Api]:
    a = Api(server)
    try:
        yield a
    finally:
        a.close()


# -- the browser ---------------------------------------------------------------------


@pytest.fixture(scope="package")
def playwright() -> Iterator[Playwright]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("the playwright wheel is not installed")
    with sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def browser(playwright: Playwright) -> Iterator[Browser]:
    path = chromium_path()
    if path is None:
        _missing(_what_is_missing() or "no Chromium")
    b = playwright.chromium.launch(executable_path=path, args=CHROMIUM_ARGS, timeout=60_000)
    try:
        yield b
    finally:
        b.close()


@dataclass(repr=False)
class Tab:
    """One browser context and page, with everything they asked the network for."""

    page: Page
    context: BrowserContext
    server: Server
    name: str
    urls: list[str] = field(default_factory=list)  # every request and WebSocket, in order
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)  # uncaught, in any frame
    failed: list[tuple[int, str]] = field(default_factory=list)  # ≥ 400; 0: no answer (why)

    def __repr__(self) -> str:
        return f"Tab({self.name}, {self.page.url})"

    def goto(self, route: str) -> None:
        """``route`` is a hash route of the SPA (``#/patients``) or a path (``/readyz``)."""
        target = f"{self.server.origin}/{route}" if route.startswith("#") else route
        if not target.startswith("http"):
            target = self.server.origin + target
        self.page.goto(target)

    def screenshot(self, name: str) -> Path:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        path = ARTIFACTS / f"{self.name}-{name}.png"
        self.page.screenshot(path=str(path))
        return path

    def outside_urls(self) -> list[str]:
        """Requests to anything but this server: the dashboard, its 3D view's origin or
        its e-stop listener (data:/blob:/about: stay in the page)."""
        ours = {
            self.server.host,
            f"127.0.0.1:{self.server.viewer_port}",
            f"127.0.0.1:{self.server.estop_port}",
        }
        out = []
        for url in self.urls:
            parts = urlsplit(url)
            if parts.scheme in ("data", "blob", "about"):
                continue
            if parts.scheme not in ("http", "https", "ws", "wss") or parts.netloc not in ours:
                out.append(url)
        return out


def readme_image(shot: Path, name: str) -> None:
    """Keep ``shot`` as the README's ``docs/img/<name>`` when asked
    (``EXOREHAB_UPDATE_SCREENSHOTS=1``): the README's screenshots are the tests'."""
    if os.environ.get("EXOREHAB_UPDATE_SCREENSHOTS") == "1":
        (ROOT / "docs" / "img").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, ROOT / "docs" / "img" / name)


def _safe(nodeid: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", nodeid.split("::", 1)[-1])[:120]


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    rep = yield
    item.stash.setdefault(_REPORTS, {})[rep.when] = rep
    return rep


_REPORTS = pytest.StashKey[dict[str, pytest.TestReport]]()


@pytest.fixture
def open_page(
    browser: Browser, server: Server, request: pytest.FixtureRequest
) -> Iterator[Callable[[tuple[int, int]], Tab]]:
    tabs: list[Tab] = []

    def make(viewport: tuple[int, int] = DESKTOP) -> Tab:
        context = browser.new_context(
            viewport={"width": viewport[0], "height": viewport[1]},
            base_url=server.origin,
        )
        context.set_default_timeout(TIMEOUT_MS)
        page = context.new_page()
        name = _safe(request.node.nodeid) + (f"-{len(tabs)}" if tabs else "")
        tab = Tab(page, context, server, name)
        context.on("request", lambda r: tab.urls.append(r.url))
        page.on("websocket", lambda ws: tab.urls.append(ws.url))
        page.on(
            "console",
            lambda m: tab.console_errors.append(m.text) if m.type == "error" else None,
        )
        page.on("pageerror", lambda e: tab.page_errors.append(str(e)))
        context.on(
            "response", lambda r: tab.failed.append((r.status, r.url)) if r.status >= 400 else None
        )
        context.on("requestfailed", lambda r: tab.failed.append((0, f"{r.url} {r.failure}")))
        tabs.append(tab)
        return tab

    try:
        yield make
    finally:
        reports = request.node.stash.get(_REPORTS, {})
        failed = any(r.failed for r in reports.values())
        for tab in tabs:
            if failed:
                with contextlib.suppress(Exception):
                    tab.screenshot("failure")
                    (ARTIFACTS / f"{tab.name}-failure.txt").write_text(
                        "console errors:\n"
                        + "\n".join(tab.console_errors)
                        + "\n\npage errors:\n"
                        + "\n".join(tab.page_errors)
                        + "\n\nfailed requests:\n"
                        + "\n".join(f"{c} {u}" for c, u in tab.failed)
                        + "\n\nrequests:\n"
                        + "\n".join(tab.urls)
                    )
            with contextlib.suppress(Exception):
                tab.context.close()


@pytest.fixture
def ui(open_page: Callable[[tuple[int, int]], Tab]) -> Tab:
    return open_page(DESKTOP)


@pytest.fixture
def tablet(open_page: Callable[[tuple[int, int]], Tab]) -> Tab:
    return open_page(TABLET)


# -- flows through the UI (the contract's labels and ids) ----------------------------

try:  # the test modules take `expect` from here: collecting them needs no playwright
    from playwright.sync_api import expect
except ImportError:  # pragma: no cover - the fixtures skip or fail first
    expect = None  # type: ignore[assignment]

START_S = 90.0  # [s] a session's control process starts (spawn, imports) on a loaded VM
ARM_NODE = "/arm/"  # app/viewer/scene.py: /arm/sphere, /arm/cylinder, /arm/box


def login(tab: Tab, username: str = USERNAME, password: str = PASSWORD) -> None:
    """Sign in through the login page; returns once the signed-in frame shows."""
    page = tab.page
    tab.goto("#/login")
    page.get_by_label("Username", exact=True).fill(username)
    page.get_by_label("Password", exact=True).fill(password)
    page.get_by_role("button", name="Sign in", exact=True).click()
    expect(page.locator("#sign-out")).to_be_visible()  # "Sign out", or in the user's language


# Words a French page must not show: common English words of the dashboard's sentences
# (none is also French). english_in(page) lists those it finds in the visible text.
ENGLISH = re.compile(
    r"\b(the|and|with|from|this|that|your|please|session|sessions|exercise|exercises|"
    r"start|stop|save|cancel|range|error|joint|joints|speed|repetitions?|notes?|"
    r"progress|history|pain|done|not|none|new|of|to|is|are|at|on|in|by|for|or|no|yes)\b",
    re.IGNORECASE,
)


def english_in(page: Any, data: tuple[str, ...] = ()) -> list[str]:
    """The English words (``ENGLISH``) in ``page``'s visible text, once each, less the
    strings ``data`` (a test's own patient codes, exercise names)."""
    text = page.evaluate("() => document.body.innerText")
    for d in data:
        text = text.replace(d, " ")
    return sorted({m.lower() for m in ENGLISH.findall(text)})


@contextlib.contextmanager
def reading(api: Api, language: str) -> Iterator[None]:
    """The therapist's account reads ``language`` meanwhile (PATCH /users/me), then the
    clinic's again (the e2e server is shared by every test)."""
    api.ok("PATCH", "/users/me", json={"language": language})
    try:
        yield
    finally:
        api.ok("PATCH", "/users/me", json={"language": None})


@pytest.fixture
def french(ui: Tab, api: Api) -> Iterator[Tab]:
    """``ui`` signed in as the therapist whose account reads French."""
    with reading(api, "fr"):
        login(ui)
        expect(ui.page.locator("html")).to_have_attribute("lang", "fr")
        yield ui


def state(tab: Tab) -> Any:
    return tab.page.locator("#session-state")


def start(tab: Tab) -> None:
    """Press Start on the live view; returns once ``#session-state`` is ``running``
    (in whatever language the page speaks: its ``data-state``)."""
    tab.page.locator("button[data-action=start]").click()
    expect(state(tab)).to_have_attribute("data-state", "running", timeout=START_S * 1000)


def open_live(tab: Tab, session_id: int) -> None:
    tab.goto(f"#/sessions/{session_id}")
    expect(tab.page.locator("#session-state")).to_be_visible()


def live_running(tab: Tab, api: Api) -> int:
    """A seeded session (API), opened in the live view after signing in, and started."""
    sid = api.session(api.patient()["id"])
    login(tab)
    open_live(tab, sid)
    start(tab)
    return sid


def hook(tab: Tab) -> dict[str, int]:
    """``window.exorehab``: frames received, plot redraws."""
    got = tab.page.evaluate(
        "() => window.exorehab && {frames: window.exorehab.frames,"
        " plotUpdates: window.exorehab.plotUpdates}"
    )
    assert got, "window.exorehab is not defined"
    return {"frames": int(got["frames"]), "plotUpdates": int(got["plotUpdates"])}


def wait_streaming(tab: Tab, more: int = 3, timeout_ms: int = TIMEOUT_MS) -> dict[str, int]:
    """Wait until frames and plot redraws both grew by ``more``; the new counts."""
    before = hook(tab)
    tab.page.wait_for_function(
        "([f, p]) => window.exorehab.frames >= f && window.exorehab.plotUpdates >= p",
        arg=[before["frames"] + more, before["plotUpdates"] + more],
        timeout=timeout_ms,
    )
    return hook(tab)


def viewer_iframe(tab: Tab) -> Any:
    """The 3D view's iframe: ``#viewer-box`` > ``iframe#viewer``, titled "3D view"."""
    iframe = tab.page.locator("#viewer-box iframe#viewer")
    expect(iframe).to_have_attribute("title", "3D view")
    return iframe


VIEWER_NODES = """(prefix) => {
  const m = window.__viserMutable;
  if (!m) return null;
  const names = Object.keys(m.nodeRefFromName)
    .filter((n) => n.startsWith(prefix) && m.nodeRefFromName[n]);
  return names.length ? names : null;
}"""


def viewer_frame(tab: Tab) -> Any:
    """The 3D view's frame (Playwright's ``Frame``). The iframe comes from the view's own
    origin (another port, ``Origin-Agent-Cluster: ?1``: its own renderer process), so
    the page cannot reach into it: the tests evaluate in the frame itself, as the
    browser's debugger can. The ``Frame`` follows the iframe across its reloads."""
    handle = viewer_iframe(tab).element_handle()
    frame = handle.content_frame() if handle is not None else None
    assert frame is not None, "the 3D view iframe has no frame"
    return frame


def arm_nodes(tab: Tab, timeout_ms: int = 60_000) -> list[str]:
    """Wait for the arm's scene nodes in the viser client; their names. Polled with
    ``Frame.evaluate`` (a bounded loop): ``wait_for_function`` compiles its predicate
    from a string, which the view's CSP (no ``'unsafe-eval'``) refuses."""
    frame = viewer_frame(tab)
    deadline = time.monotonic() + timeout_ms / 1e3
    while True:
        names = frame.evaluate(VIEWER_NODES, ARM_NODE)
        if names:
            return [str(n) for n in names]
        assert time.monotonic() < deadline, f"no {ARM_NODE} node in the 3D view"
        tab.page.wait_for_timeout(200)


def in_viewer(tab: Tab, function: str, arg: Any = None) -> Any:
    """Evaluate ``function(win, arg)`` in the 3D view's frame (``win``: its window)."""
    return viewer_frame(tab).evaluate(f"(arg) => ({function})(window, arg)", arg)


def dismiss_viewer_notices(tab: Tab) -> None:
    """Close viser's notices in the 3D view (here: "Software WebGL rendering detected",
    which SwiftShader causes and a tablet with a GPU never shows)."""
    in_viewer(
        tab,
        "(win) => win.document.querySelectorAll('.mantine-Notification-root button')"
        ".forEach((b) => b.click())",
    )
    tab.page.wait_for_timeout(400)  # the notice's exit transition


def box(tab: Tab, selector: str) -> FloatRect:
    b = tab.page.locator(selector).bounding_box()
    assert b is not None, f"{selector} is not displayed"
    return b


def inside(b: FloatRect | None, width: int, height: int | None = None) -> bool:
    """Whether box ``b`` (a bounding box: page pixels) lies within a viewport ``width``
    wide (and ``height`` high, when given), to half a pixel; ``None`` (not displayed)
    is not inside."""
    if b is None:
        return False
    ok = b["x"] >= -0.5 and b["x"] + b["width"] <= width + 0.5
    if height is not None:
        ok = ok and b["y"] >= -0.5 and b["y"] + b["height"] <= height + 0.5
    return ok


def from_the_library(tab: Tab, link: str, heading: str) -> None:
    """Sign in, open the exercise library, follow its ``link`` (by name) and wait for
    the page's ``heading``."""
    login(tab)
    tab.goto("#/exercises")
    tab.page.get_by_role("link", name=link).click()
    expect(tab.page.get_by_role("heading", name=heading)).to_be_visible()


def choose(page: Any, label: str, pattern: str) -> None:
    """Choose the first option of the select labelled ``label`` whose text matches
    ``pattern`` (a regular expression, case-insensitive)."""
    sel = page.get_by_label(label, exact=True)
    expect(sel.locator("option", has_text=re.compile(pattern, re.I)).first).to_be_attached()
    texts = sel.locator("option").all_inner_texts()
    values = sel.locator("option").evaluate_all("(os) => os.map((o) => o.value)")
    matches = [v for t, v in zip(texts, values, strict=True) if re.search(pattern, t, re.I)]
    assert matches, f"{label}: no option matches {pattern!r} in {texts}"
    sel.select_option(value=matches[0])
