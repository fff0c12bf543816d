"""Nothing exposed that need not be (issue 11): the API docs and schema are off in
production unless ``EXOREHAB_API_DOCS`` turns them on, and no listener of
``exorehab serve`` (the dashboard, the 3D view's own listener, the control runtime's
e-stop listener) names its software in a ``server`` header."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from app.bench_runtime import launch_serve
from app.server import Settings, create_app
from app.server.headers import CSP, DOCS_CSP, csp, viser_csp

DOCS = ("/docs", "/redoc", "/openapi.json", "/docs/oauth2-redirect")
SECRET = "test-secret-" + "Xq7pL2" * 8
READY_S = 90.0  # [s] bound for `exorehab serve` (and its control runtime) to be ready


def _app(tmp_path: Path, database_url: str, **changes: object) -> TestClient:
    settings = Settings(
        data_dir=tmp_path / "data", database_url=database_url, secret_key=SECRET, **changes
    )
    return TestClient(create_app(settings, runtime=None))


@pytest.mark.parametrize(
    ("changes", "served"),
    [
        ({"env": "production"}, False),
        ({"env": "production", "api_docs": True}, True),
        ({"env": "development"}, True),
        ({"env": "development", "api_docs": False}, False),
    ],
)
def test_the_docs_and_schema_are_off_in_production_unless_enabled(
    tmp_path, database_url, changes, served
) -> None:
    with _app(tmp_path, database_url, **changes) as client:
        for path in DOCS:
            r = client.get(path)
            assert r.status_code == (200 if served else 404), (path, changes)
        # the API itself answers either way, and the schema still builds in-process
        assert client.get("/healthz").status_code == 200
        assert "/api/v1/patients" in client.app.openapi()["paths"]


def test_a_production_server_with_docs_off_still_serves_the_ui(tmp_path, database_url) -> None:
    with _app(tmp_path, database_url, env="production") as client:
        r = client.get("/")
        if r.status_code == 200:  # a source tree with static/: the UI is unaffected
            assert r.headers["content-type"].startswith("text/html")
        assert client.get("/docs").status_code == 404  # not the UI's page either


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))  # all bound at once: n different ports
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()


def _banner(r: httpx.Response) -> str | None:
    return r.headers.get("server")


def test_no_listener_of_exorehab_serve_sends_a_server_banner(tmp_path) -> None:
    """A real ``exorehab serve`` in production mode: every answer of its three listeners,
    found or not (a 404, a 405/501 of a method nobody serves, a 401), has no ``server``
    header, and the docs are not there."""
    viewer_port, estop_port = _free_ports(2)
    env = {k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_")}
    data = tmp_path / "data"
    data.mkdir()
    env.update(
        EXOREHAB_ENV="production",
        EXOREHAB_SECRET_KEY=SECRET,
        EXOREHAB_DATA_DIR=str(data),
        EXOREHAB_VIEWER_PORT=str(viewer_port),
        EXOREHAB_ESTOP_PORT=str(estop_port),
    )
    proc, port, log = launch_serve(data, env, "a long admin password for this test", READY_S)
    web = f"http://127.0.0.1:{port}"
    viewer = f"http://127.0.0.1:{viewer_port}"
    estop = f"http://127.0.0.1:{estop_port}"
    try:
        answers = {
            "dashboard /healthz": httpx.get(f"{web}/healthz", timeout=10),
            "dashboard /docs": httpx.get(f"{web}/docs", timeout=10),
            "dashboard /openapi.json": httpx.get(f"{web}/openapi.json", timeout=10),
            "dashboard /metrics": httpx.get(f"{web}/metrics", timeout=10),
            "dashboard PUT /healthz": httpx.put(f"{web}/healthz", timeout=10),
            "viewer /viser/": httpx.get(f"{viewer}/viser/", timeout=10),
            "viewer /": httpx.get(f"{viewer}/", timeout=10),
            "estop /estop/healthz": httpx.get(f"{estop}/estop/healthz", timeout=10),
            "estop POST /estop/1": httpx.post(f"{estop}/estop/1", timeout=10),
            "estop PUT (stdlib's 501)": httpx.put(f"{estop}/estop/1", timeout=10),
        }
    finally:
        proc.send_signal(signal.SIGTERM)  # by its PID: the process this test started
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        log.close()
    statuses = {what: r.status_code for what, r in answers.items()}
    assert statuses["dashboard /healthz"] == 200, statuses
    assert statuses["dashboard /docs"] == statuses["dashboard /openapi.json"] == 404, statuses
    assert statuses["dashboard /metrics"] == 401, statuses
    assert statuses["estop /estop/healthz"] == 200, statuses
    assert statuses["estop PUT (stdlib's 501)"] == 501, statuses
    banners = {what: _banner(r) for what, r in answers.items() if _banner(r) is not None}
    assert not banners, banners


def _script_src(policy: str) -> str:
    directives = dict(d.strip().split(" ", 1) for d in policy.split(";") if d.strip())
    return directives["script-src"]


def test_only_the_3d_view_allows_webassembly_and_nothing_allows_eval(
    tmp_path, database_url
) -> None:
    """``'wasm-unsafe-eval'`` (viser's zstd decoder) on the 3D view's origin only; no
    ``'unsafe-eval'`` anywhere (the browser side: tests/e2e/test_csp.py)."""
    view = _script_src(viser_csp(["'sha256-abc='"], ["http://127.0.0.1:8000"]))
    assert "'wasm-unsafe-eval'" in view.split() and "'unsafe-eval'" not in view.split()
    with _app(tmp_path, database_url) as client:
        for path in ("/healthz", "/", "/api/v1/patients", "/docs"):
            page = _script_src(client.get(path).headers["content-security-policy"])
            assert "'wasm-unsafe-eval'" not in page.split(), path
            assert "'unsafe-eval'" not in page.split(), path
    for policy in (CSP, DOCS_CSP, csp(["http://127.0.0.1:8001"], ["http://127.0.0.1:8002"])):
        assert "unsafe-eval" not in _script_src(policy)
