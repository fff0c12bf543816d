"""``GET /metrics``: Prometheus text with request latency, loop health and stop counters,
for the scrape token or an admin only (issue 11)."""

from __future__ import annotations

import re

import pytest
from pydantic import SecretStr

from app.server import Settings, create_app
from app.server.models import User
from app.server.security import create_view_token

from .conftest import add_user, token_headers
from .test_sessions import _act, _patient, _session, _wait

SCRAPE_TOKEN = "scrape-" + "k3Y9w" * 8  # ≥ 32 characters, varied


def _value(text: str, name: str, labels: str = "") -> float:
    m = re.search(rf"^{re.escape(name)}{re.escape(labels)} ([0-9.e+-]+)$", text, re.M)
    assert m, f"{name}{labels} not in /metrics"
    return float(m.group(1))


def test_metrics_report_requests_loop_health_and_stops(client, team) -> None:
    alice, admin = team.alice, team.admin.headers
    client.get("/healthz")
    text = client.get("/metrics", headers=admin).text
    assert (
        'exorehab_http_request_duration_seconds_count{method="GET",route="/healthz",status="200"}'
        in text
    )
    assert _value(text, "exorehab_sessions_active") == 0
    sid = _session(client, alice, _patient(client, alice))
    _act(client, alice, sid, "start")
    _wait(client, alice, sid, ("completed",))
    text = client.get("/metrics", headers=admin).text
    assert _value(text, "exorehab_loop_cycles", f'{{session="{sid}"}}') > 10000  # ~15 s at 1 kHz
    assert f'exorehab_loop_lateness_microseconds{{quantile="0.99",session="{sid}"}}' in text
    assert _value(text, "exorehab_session_estops_total") == 0
    sid2 = _session(
        client,
        alice,
        _patient(client, alice, code="P-002"),
        exercises=[{"exercise_id": "elbow-flexion", "repetitions": 10}],
    )
    _act(client, alice, sid2, "start")
    _act(client, alice, sid2, "estop")
    text = client.get("/metrics", headers=admin).text
    assert _value(text, "exorehab_session_estops_total") == 1
    assert "P-00" not in text and "alice" not in text  # no patient or user data


@pytest.fixture
def scraped(settings: Settings):
    """An app (no runtime) with a scrape token, its lifespan running."""
    from fastapi.testclient import TestClient

    app = create_app(
        settings.model_copy(update={"metrics_token": SecretStr(SCRAPE_TOKEN)}), runtime=None
    )
    with TestClient(app) as c:
        yield c


def _bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def test_metrics_answer_the_scrape_token_and_an_admin_only(scraped) -> None:
    app = scraped.app
    admin = add_user(app, "admin", "admin")
    therapist = add_user(app, "alice", "therapist")
    former = add_user(app, "former", "admin", active=False)
    with app.state.sessionmaker() as s:
        user = s.get(User, admin)
        assert user is not None
        view = create_view_token(user, app.state.settings, "sessions/1")
    for headers in (_bearer(SCRAPE_TOKEN), token_headers(app, admin)):
        r = scraped.get("/metrics", headers=headers)
        assert r.status_code == 200, r.text
        assert "exorehab_sessions_active" in r.text
    refused = {
        "none": {},
        "a therapist": token_headers(app, therapist),
        "a deactivated admin": token_headers(app, former),
        "an admin's view token": _bearer(view),
        "a wrong scrape token": _bearer(SCRAPE_TOKEN[:-1] + "x"),
        "a prefix of it": _bearer(SCRAPE_TOKEN[:8]),
        "the token, longer": _bearer(SCRAPE_TOKEN + "x"),
        "another scheme": {"Authorization": f"Basic {SCRAPE_TOKEN}"},
        "the token as a query": {},
    }
    for what, headers in refused.items():
        params = {"token": SCRAPE_TOKEN} if what == "the token as a query" else None
        r = scraped.get("/metrics", headers=headers, params=params)
        assert r.status_code == 401, what
        # the same bare answer whatever was wrong: nothing to learn from it
        assert r.json() == {"detail": "not authenticated"}, what
        assert r.headers["www-authenticate"] == "Bearer", what
        assert "exorehab_" not in r.text


def test_without_a_scrape_token_only_an_admin_reads_metrics(client, team) -> None:
    assert client.app.state.settings.metrics_token is None
    assert client.get("/metrics").status_code == 401
    assert client.get("/metrics", headers=_bearer("")).status_code == 401
    assert client.get("/metrics", headers=team.alice.headers).status_code == 401
    assert client.get("/metrics", headers=team.admin.headers).status_code == 200


def test_the_scrape_token_is_checked_like_a_secret(tmp_path) -> None:
    base = {"data_dir": tmp_path / "data"}
    for weak in ("changeme", "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa", "short-but-varied-1234"):
        with pytest.raises(ValueError, match="EXOREHAB_METRICS_TOKEN"):
            Settings(**base, metrics_token=weak)
    path = tmp_path / "metrics_token"
    path.write_text(SCRAPE_TOKEN + "\n")
    made = Settings(**base, metrics_token_file=path)
    assert made.metrics_token is not None
    assert made.metrics_token.get_secret_value() == SCRAPE_TOKEN
    with pytest.raises(ValueError, match="one way only"):
        Settings(**base, metrics_token_file=path, metrics_token=SCRAPE_TOKEN)
