"""The deployment's real-time policy (``EXOREHAB_DEADLINE_*``) reaches a session's safety layer."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from multiprocessing import Pipe

import pytest

from app.runtime.spec import PlanItem, SessionSpec
from app.runtime.telemetry import FrameRing
from app.runtime.worker import Worker


@contextlib.contextmanager
def _opened(**policy) -> Iterator[Worker]:
    spec = SessionSpec(
        session_id=1,
        mode="passive",
        plan=(PlanItem("elbow-flexion"),),
        controller="pd-gravity",
        clock="fast",
        **policy,
    )
    ring = FrameRing(7, capacity=16)
    a, b = Pipe()
    try:
        yield Worker(a, spec, ring)
    finally:
        ring.close()
        a.close()
        b.close()


def _worker(**policy) -> Worker:
    with _opened(**policy) as w:
        return w


def test_the_default_policy_is_the_clinical_one() -> None:
    c = _worker().safety.config
    assert (c.max_missed_per_s, c.max_gap_s) == (50, 0.02)


def test_a_configured_policy_is_the_one_the_session_enforces() -> None:
    w = _worker(max_missed_per_s=3, max_gap_s=0.005)
    assert (w.safety.config.max_missed_per_s, w.safety.config.max_gap_s) == (3, 0.005)
    w.safety.deadline(5, 0.1)  # one 5 ms overrun: the gap limit
    assert w.safety.fault is not None and "stalled for 5 ms" in w.safety.fault.message


def test_the_server_setting_is_checked() -> None:
    from pydantic import ValidationError

    from app.server import Settings

    with pytest.raises(ValidationError, match="deadline_max_gap_ms"):
        Settings(deadline_max_gap_ms=0.5)


class _Clock:
    t = 50.0

    def __call__(self) -> float:
        return self.t


def test_the_heartbeat_watch_uses_the_sessions_timeout_and_every_beat_feeds_it() -> None:
    assert _worker().heartbeat.timeout == 0.5  # the clinical default
    # EXOREHAB_HEARTBEAT_TIMEOUT_S (the tests' servers: 5 s)
    with _opened(heartbeat_timeout_s=2.0) as w:
        _beats_feed_the_watch(w)


def _beats_feed_the_watch(w: Worker) -> None:
    assert w.heartbeat.timeout == 2.0
    clock = _Clock()
    w.heartbeat.now = clock
    w.handle({"cmd": "hb"})
    clock.t += 1.9
    assert not w.heartbeat.expired
    w.handle({"cmd": "hb"})  # a beat: watched afresh
    clock.t += 2.0
    assert not w.heartbeat.expired
    clock.t += 0.01
    assert w.heartbeat.expired  # the run loop then brakes and leaves (Worker._lost)


def test_the_heartbeat_setting_is_checked() -> None:
    from pydantic import ValidationError

    from app.server import Settings

    assert Settings().heartbeat_timeout_s == 0.5
    with pytest.raises(ValidationError, match="heartbeat_timeout_s"):
        Settings(heartbeat_timeout_s=0.05)
