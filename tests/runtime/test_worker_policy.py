"""The deployment's real-time policy (``EXOREHAB_DEADLINE_*``) reaches a session's safety layer."""

from __future__ import annotations

from multiprocessing import Pipe

import pytest

from app.runtime.spec import PlanItem, SessionSpec
from app.runtime.telemetry import FrameRing
from app.runtime.worker import Worker


def _worker(**policy) -> Worker:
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
        return Worker(a, spec, ring)
    finally:
        ring.close()
        a.close()
        b.close()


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
