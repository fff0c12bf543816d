"""The app itself: probes, the lifespan's runtime hook, request ids, logs, 500s, CORS, docs."""

from __future__ import annotations

import json
import logging

from fastapi.testclient import TestClient

from app.server import create_app
from app.server.db import make_engine
from app.server.logs import JsonFormatter


def test_healthz_and_readyz(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 200
    assert r.json() == {
        "ready": True,
        "database": "ok",
        "migrations": "0008 (head 0008)",
        "runtime": "ready",  # the default app carries the control runtime
    }


def test_readyz_without_a_runtime(settings):
    with TestClient(create_app(settings, runtime=None)) as client:
        assert client.get("/readyz").json()["runtime"] == "not configured"


def test_readyz_is_503_when_the_database_is_unreachable(client, app, tmp_path):
    good = app.state.engine
    app.state.engine = make_engine(f"sqlite:///{tmp_path / 'missing' / 'dir' / 'x.db'}")
    try:
        r = client.get("/readyz")
    finally:
        app.state.engine.dispose()
        app.state.engine = good
    assert r.status_code == 503
    assert r.json()["ready"] is False and r.json()["database"].startswith("unreachable")


class FakeRuntime:
    """Stands in for the control runtime, to test the lifespan's hook (not a runtime)."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.is_ready = True

    def start(self) -> None:
        self.calls.append("start")

    def stop(self) -> None:
        self.calls.append("stop")

    def ready(self) -> bool:
        return self.is_ready


def test_the_lifespan_starts_and_stops_a_given_runtime(settings):
    runtime = FakeRuntime()
    app = create_app(settings, runtime=runtime)
    with TestClient(app) as client:
        assert runtime.calls == ["start"]
        assert client.get("/readyz").json()["runtime"] == "ready"
        runtime.is_ready = False
        r = client.get("/readyz")
        assert r.status_code == 503 and r.json()["runtime"] == "down"
    assert runtime.calls == ["start", "stop"]


def test_every_response_carries_a_request_id(client):
    made = client.get("/healthz").headers["x-request-id"]
    assert len(made) == 32 and made != client.get("/healthz").headers["x-request-id"]
    assert client.get("/healthz", headers={"X-Request-ID": "abc-123"}).headers["x-request-id"] == (
        "abc-123"
    )
    injected = client.get("/healthz", headers={"X-Request-ID": "bad id\nforged: line"})
    assert injected.headers["x-request-id"] != "bad id\nforged: line"


def test_access_lines_name_the_route_not_the_path(client, team, caplog):
    caplog.set_level(logging.INFO, logger="exorehab.access")
    client.get("/api/v1/patients/12345?secret=1", headers=team.alice.headers)
    [line] = [r for r in caplog.records if r.name == "exorehab.access"]
    assert line.getMessage() == "GET /api/v1/patients/{patient_id} 404"
    assert "12345" not in line.getMessage() and "secret" not in line.getMessage()
    out = json.loads(JsonFormatter().format(line))
    assert out["msg"] == line.getMessage() and "duration_ms" in out and "request_id" in out


def test_an_unhandled_error_is_a_500_with_the_request_id_and_no_data_in_the_log(
    client, app, caplog
):
    def boom() -> None:
        raise RuntimeError("patient Jane Doe, born 1950")

    app.add_api_route("/boom", boom)
    caplog.set_level(logging.INFO)
    r = client.get("/boom", headers={"X-Request-ID": "req-42"})
    assert r.status_code == 500
    assert r.json() == {"detail": "internal error", "request_id": "req-42"}
    assert r.headers["x-request-id"] == "req-42"
    text = "\n".join(JsonFormatter().format(rec) for rec in caplog.records)
    assert "unhandled RuntimeError" in text and "req-42" in text
    assert "Jane" not in text and "1950" not in text


def test_cors_is_closed_by_default(client):
    r = client.options(
        "/api/v1/patients",
        headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "GET"},
    )
    assert "access-control-allow-origin" not in r.headers


def test_cors_opens_only_to_configured_origins(settings):
    settings.cors_origins = ["https://dashboard.clinic.example"]
    with TestClient(create_app(settings)) as client:
        ok = client.get("/healthz", headers={"Origin": "https://dashboard.clinic.example"})
        assert ok.headers["access-control-allow-origin"] == "https://dashboard.clinic.example"
        other = client.get("/healthz", headers={"Origin": "https://evil.example"})
        assert "access-control-allow-origin" not in other.headers


def test_openapi_docs_describe_the_api(client):
    assert client.get("/docs").status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    assert {
        "/api/v1/auth/token",
        "/api/v1/users",
        "/api/v1/users/{user_id}",
        "/api/v1/patients",
        "/api/v1/patients/{patient_id}",
        "/api/v1/audit",
        "/healthz",
        "/readyz",
    } <= set(paths)
    assert set(paths["/api/v1/patients/{patient_id}"]) == {"get", "patch", "delete"}
