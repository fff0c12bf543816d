"""``GET /metrics``: Prometheus text format (``prometheus-client``, the reference library).

- ``exorehab_http_request_duration_seconds`` (histogram; labels: method, the route
  *template* — never ids — and status);
- per session with a control process (label: the session's numeric id, no patient
  data), the figures the control process measures itself (``app.runner.LoopStats``):
  ``exorehab_loop_lateness_microseconds`` (quantile 0.5/0.99/1 over the run; every
  cycle against its own deadline, overruns included),
  ``exorehab_loop_own_cost_microseconds`` (the loop's own work per period, same
  quantiles), ``exorehab_loop_missed_deadlines`` and ``exorehab_loop_cycles`` (over the
  run), ``exorehab_loop_missed_per_second`` and ``exorehab_loop_rate_hertz`` (over the
  last whole second; the rate is 0 while the loop is not running: a braked session);
- ``exorehab_sessions_active`` (armed, running or paused), and the counters
  ``exorehab_session_faults_total`` and ``exorehab_session_estops_total``.

It carries no patient data, but session ids and fault counts are nobody else's
business: ``GET /metrics`` answers only a bearer token that is either the scrape token
(``EXOREHAB_METRICS_TOKEN`` or ``EXOREHAB_METRICS_TOKEN_FILE``, at least 32 characters,
compared in constant time: :func:`scrape_allowed`) or the login token of an active
admin; anything else is a bare 401 (``{"detail": "not authenticated"}``, whatever was
wrong). Prometheus sends the scrape token with ``authorization: {credentials_file: …}``
(``deploy/prometheus.yml``).
"""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from typing import Any

from prometheus_client import CollectorRegistry, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from .security import token_user
from .settings import Settings

__all__ = ["CONTENT_TYPE", "Metrics", "scrape_allowed"]

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


class _RuntimeCollector(Collector):
    def __init__(self, app_state: Any) -> None:
        self.state = app_state

    def collect(self) -> Iterator[Any]:
        rt = getattr(self.state, "runtime", None)
        late = GaugeMetricFamily(
            "exorehab_loop_lateness_microseconds",
            "control-loop wake-up lateness over the session's run",
            labels=["session", "quantile"],
        )
        missed = GaugeMetricFamily(
            "exorehab_loop_missed_deadlines",
            "control periods missed in the session's run",
            labels=["session"],
        )
        cycles = GaugeMetricFamily(
            "exorehab_loop_cycles", "control periods run", labels=["session"]
        )
        cost = GaugeMetricFamily(
            "exorehab_loop_own_cost_microseconds",
            "control-loop work per period (wake-up to end of work) over the session's run",
            labels=["session", "quantile"],
        )
        missed_s = GaugeMetricFamily(
            "exorehab_loop_missed_per_second",
            "control periods missed in the last whole second",
            labels=["session"],
        )
        rate = GaugeMetricFamily(
            "exorehab_loop_rate_hertz",
            "control cycles run per second over the last whole second (0: not running)",
            labels=["session"],
        )
        active = GaugeMetricFamily("exorehab_sessions_active", "sessions armed, running or paused")
        faults = CounterMetricFamily("exorehab_session_faults", "sessions that faulted")
        estops = CounterMetricFamily("exorehab_session_estops", "emergency stops")
        n_active = 0
        sessions = dict(getattr(rt, "sessions", {}) or {})
        for sid, proc in sessions.items():
            if not getattr(proc, "alive", False):
                continue  # its control process has ended: its last figures are in the database
            if proc.state in ("armed", "running", "paused"):
                n_active += 1
            loop = (proc.status or {}).get("loop")
            if not loop:
                continue
            for family, name in ((late, "lateness"), (cost, "own_cost")):
                for q, key in (("0.5", "p50"), ("0.99", "p99"), ("1", "max")):
                    value = loop.get(f"{name}_{key}_us")
                    if value is not None:  # a control process of an older version
                        family.add_metric([str(sid), q], float(value))
            missed.add_metric([str(sid)], float(loop.get("missed_deadlines") or 0))
            cycles.add_metric([str(sid)], float(loop.get("cycles") or 0))
            if "missed_per_s" in loop:
                missed_s.add_metric([str(sid)], float(loop["missed_per_s"] or 0))
            if "rate_hz" in loop:
                rate.add_metric([str(sid)], float(loop["rate_hz"] or 0.0))
        active.add_metric([], n_active)
        faults.add_metric([], float(getattr(rt, "faults_total", 0)))
        estops.add_metric([], float(getattr(rt, "estops_total", 0)))
        yield from (late, cost, missed, missed_s, rate, cycles, active, faults, estops)


class Metrics:
    """The app's own registry (one per app: tests build many apps in one process)."""

    def __init__(self, app_state: Any) -> None:
        self.registry = CollectorRegistry()
        self.requests = Histogram(
            "exorehab_http_request_duration_seconds",
            "HTTP request latency",
            ["method", "route", "status"],
            registry=self.registry,
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10),
        )
        self.registry.register(_RuntimeCollector(app_state))

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        self.requests.labels(method, route, str(status)).observe(seconds)

    def render(self) -> bytes:
        return generate_latest(self.registry)


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).digest()


def scrape_allowed(
    token: str, settings: Settings, sessions: Callable[[], AbstractContextManager[Any]]
) -> bool:
    """Whether a bearer ``token`` may read ``/metrics``: the scrape token (compared as
    SHA-256 digests with :func:`hmac.compare_digest`: constant time, whatever the
    lengths), else an active admin's login token (``sessions``: the app's sessionmaker;
    a view token or a therapist's is refused)."""
    expected = settings.metrics_token
    if expected is not None and hmac.compare_digest(
        _digest(token), _digest(expected.get_secret_value())
    ):
        return True
    with sessions() as session:
        user = token_user(token, settings, session)
        return user is not None and user.role == "admin"
