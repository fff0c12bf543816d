"""The 3D view's own origin (``app.viewer.listener``, issue 10 "STOP waits behind the 3D
view"): a second listener of the dashboard that serves viser's page and the relays
only, every answer with ``Origin-Agent-Cluster: ?1`` and framed by the dashboard only;
the dashboard serves no ``/viser/`` page and frames that origin."""

from __future__ import annotations

import socket

import httpx
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from app.server import Settings, create_app
from app.server.headers import dashboard_origins, host_of, viewer_origin

# what the dashboard serves, and the viewer's origin must not
NOT_HERE = [
    ("GET", "/"),
    ("GET", "/index.html"),
    ("GET", "/js/app.js"),
    ("GET", "/healthz"),
    ("GET", "/readyz"),
    ("GET", "/metrics"),
    ("GET", "/docs"),
    ("GET", "/openapi.json"),
    ("GET", "/api/v1/patients"),
    ("GET", "/api/v1/sessions"),
    ("GET", "/api/v1/exercises"),
    ("POST", "/api/v1/auth/token"),
    ("POST", "/api/v1/sessions/1/view-token"),
    ("POST", "/api/v1/sessions/1/estop"),
    ("GET", "/api/v1/sessions/1/viser"),  # the relay is a WebSocket only
]


def _directives(csp: str) -> dict[str, str]:
    return dict(d.strip().split(" ", 1) for d in csp.split(";"))


def _assert_viewer_headers(r: httpx.Response, dashboard: str) -> None:
    assert r.headers["origin-agent-cluster"] == "?1", (r.request.url, r.headers)
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["referrer-policy"] == "no-referrer"
    assert "x-frame-options" not in r.headers  # frame-ancestors names the dashboard
    assert dashboard in _directives(r.headers["content-security-policy"])["frame-ancestors"]


def test_the_viewer_listener_serves_only_the_view_with_origin_agent_cluster(
    client, live, team
) -> None:
    dashboard = f"http://127.0.0.1:{client.app.state.settings.port}"
    with httpx.Client(base_url=f"http://{live}", timeout=30, headers=team.alice.headers) as http:
        page = http.get("/viser/")
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert b"data-p=" in page.content  # viser's client (its compressed app)
        _assert_viewer_headers(page, dashboard)
        redirect = http.get("/viser", follow_redirects=False)
        assert redirect.status_code == 308 and redirect.headers["location"] == "/viser/"
        _assert_viewer_headers(redirect, dashboard)
        for method, path in NOT_HERE:
            r = http.request(method, path)
            assert r.status_code == 404, (method, path, r.status_code, r.text[:200])
            _assert_viewer_headers(r, dashboard)
    # and the dashboard, with the same login, answers those
    assert client.get("/api/v1/patients", headers=team.alice.headers).status_code == 200
    assert client.get("/healthz").status_code == 200


def test_the_viewer_is_framed_by_the_dashboard_only_as_the_browser_reaches_it(live) -> None:
    with httpx.Client(base_url=f"http://{live}", timeout=30) as http:
        direct = http.get("/viser/", headers={"Host": "localhost:1234"})
        assert _directives(direct.headers["content-security-policy"])["frame-ancestors"] == (
            "http://localhost:8000 http://localhost"  # the dashboard's port, or a proxy's
        )
        # behind the TLS proxy (a trusted address: uvicorn takes its forwarded scheme)
        proxied = http.get(
            "/viser/",
            headers={"Host": "exorehab.clinic.lan:8443", "X-Forwarded-Proto": "https"},
        )
        ancestors = _directives(proxied.headers["content-security-policy"])["frame-ancestors"]
        assert ancestors.split() == [
            "https://exorehab.clinic.lan:8000",
            "https://exorehab.clinic.lan",
        ]
        garbage = http.get("/viser/", headers={"Host": "a b;c"})
        assert _directives(garbage.headers["content-security-policy"])["frame-ancestors"] == (
            "'none'"
        )


def test_the_dashboard_frames_the_viewers_origin_and_serves_no_viser_page(client, team) -> None:
    port = client.app.state.viewer_listener.port
    for path in ("/viser/", "/viser"):
        r = client.get(path, follow_redirects=False)
        assert r.status_code == 404, path
        assert r.headers["x-frame-options"] == "DENY"
        assert "origin-agent-cluster" not in r.headers
    page = client.get("/", headers={"Host": "localhost:8000"})
    directives = _directives(page.headers["content-security-policy"])
    assert directives["frame-src"] == f"http://localhost:{port}"
    assert directives["frame-ancestors"] == "'none'"
    r = client.post("/api/v1/exercises/elbow-flexion/view-token", headers=team.alice.headers)
    assert r.status_code == 200 and r.json()["viewer_url"] == f"http://testserver:{port}"


def test_behind_a_proxy_the_public_viewer_url_is_framed(tmp_path) -> None:
    settings = Settings(
        data_dir=tmp_path / "data", viewer_public_url="https://exorehab.clinic.lan:8443/"
    )
    assert settings.viewer_public_url == "https://exorehab.clinic.lan:8443"
    with TestClient(create_app(settings, runtime=None)) as c:
        page = c.get("/", headers={"Host": "exorehab.clinic.lan"})
        assert (
            "frame-src https://exorehab.clinic.lan:8443;" in page.headers["content-security-policy"]
        )


@pytest.mark.parametrize("bad", ["/", "viewer:8443", "ftp://x", "https://x/?a=1", "//x:1"])
def test_a_viewer_public_url_must_be_an_absolute_http_url(tmp_path, bad) -> None:
    with pytest.raises(ValidationError, match="VIEWER_PUBLIC_URL"):
        Settings(data_dir=tmp_path / "data", viewer_public_url=bad)


def test_the_listener_binds_the_setting_and_stops_with_the_app(tmp_path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = create_app(Settings(data_dir=tmp_path / "data", viewer_port=port), runtime=None)
    with TestClient(app):
        assert app.state.viewer_listener.port == port
        r = httpx.get(f"http://127.0.0.1:{port}/viser/", timeout=30)
        assert r.status_code == 200 and r.headers["origin-agent-cluster"] == "?1"
    assert not app.state.viewer_listener.running
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"http://127.0.0.1:{port}/viser/", timeout=5)


def test_a_viewer_port_in_use_fails_at_start_up(tmp_path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        app = create_app(Settings(data_dir=tmp_path / "data", viewer_port=port), runtime=None)
        with pytest.raises(OSError), TestClient(app):
            pass


def test_origins_from_host_headers() -> None:
    assert host_of("127.0.0.1:8000") == "127.0.0.1"
    assert host_of("[::1]:8000") == "[::1]"
    assert host_of("Exorehab.Clinic.lan") == "exorehab.clinic.lan"
    for bad in ("", "a b", "x:notaport", "x;y", "x/y"):
        assert host_of(bad) is None, bad
    assert viewer_origin("", 8002, "localhost:8000") == "http://localhost:8002"
    assert viewer_origin("", 0, "localhost:8000") is None  # not bound yet
    assert viewer_origin("https://site:8443", 0, "anything") == "https://site:8443"
    assert dashboard_origins("http", "127.0.0.1:9", 8000, ["https://other.lan"]) == [
        "http://127.0.0.1:8000",
        "http://127.0.0.1",
        "https://other.lan",
    ]
    assert dashboard_origins("http", "a b", 8000) == []
