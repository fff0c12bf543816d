"""``GET /metrics``: Prometheus text with request latency, loop health and stop counters."""

from __future__ import annotations

import re

from .test_sessions import _act, _patient, _session, _wait


def _value(text: str, name: str, labels: str = "") -> float:
    m = re.search(rf"^{re.escape(name)}{re.escape(labels)} ([0-9.e+-]+)$", text, re.M)
    assert m, f"{name}{labels} not in /metrics"
    return float(m.group(1))


def test_metrics_report_requests_loop_health_and_stops(client, team) -> None:
    alice = team.alice
    client.get("/healthz")
    text = client.get("/metrics").text
    assert (
        'exorehab_http_request_duration_seconds_count{method="GET",route="/healthz",status="200"}'
        in text
    )
    assert _value(text, "exorehab_sessions_active") == 0
    sid = _session(client, alice, _patient(client, alice))
    _act(client, alice, sid, "start")
    _wait(client, alice, sid, ("completed",))
    text = client.get("/metrics").text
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
    text = client.get("/metrics").text
    assert _value(text, "exorehab_session_estops_total") == 1
    assert "P-00" not in text and "alice" not in text  # no patient or user data
