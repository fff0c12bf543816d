"""A plan's reference leaves headroom below the safety layer's velocity limit
(``app.runtime.plan.REFERENCE_SPEED_FRACTION``): just above it is refused with a 422
naming the joint, its speed and the allowed maximum in °/s; just below it is accepted
and a whole simulated session (``fast`` clock: the real loop, unpaced) completes
without a velocity fault."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest

from app.runtime.plan import REFERENCE_SPEED_FRACTION, reference_speed_limit
from app.server import exercises as service
from app.server.validation import JOINT_WORDS
from plant import load_robot

from .conftest import patient_body

LIMIT_DEG_S = 90.0  # the ETS-MARSE's velocity limit (app.safety faults above it)
ALLOWED_DEG_S = REFERENCE_SPEED_FRACTION * LIMIT_DEG_S


def test_the_headroom_is_the_declared_share_of_every_joint_limit() -> None:
    robot = load_robot("ets-marse")
    assert np.allclose(np.degrees(robot.velocity_limit), LIMIT_DEG_S)
    assert 0.0 < REFERENCE_SPEED_FRACTION < 1.0
    assert np.allclose(np.degrees(reference_speed_limit(robot)), ALLOWED_DEG_S)
    # custom exercises are checked on the device with the same cap as plans
    assert np.allclose(service.device_check_limits(robot).velocity, reference_speed_limit(robot))


def _plan(client, actor, exercise_id: str, speed: float):
    r = client.post("/api/v1/patients", json=patient_body("P-MARGIN"), headers=actor.headers)
    assert r.status_code == 201, r.text
    body = {
        "patient_id": r.json()["id"],
        "exercises": [{"exercise_id": exercise_id, "repetitions": 1, "speed": speed}],
        "clock": "fast",
    }
    return client.post("/api/v1/sessions", json=body, headers=actor.headers)


def _fastest(client, actor, exercise_id: str) -> tuple[int, float, float]:
    """The joint whose reference is fastest, its peak [°/s] at speed 1, and the plan
    speed that brings it to the allowed maximum (the exercise's own figures)."""
    r = client.get(f"/api/v1/exercises/{exercise_id}", headers=actor.headers)
    assert r.status_code == 200, r.text
    peak = r.json()["peak_speed_rad_s"]
    j = int(np.argmax(peak))
    return j, math.degrees(peak[j]), math.radians(ALLOWED_DEG_S) / peak[j]


# elbow flexion: J4 alone; diagonal reaching: the library's largest measured overshoot
@pytest.mark.parametrize("exercise_id", ["elbow-flexion", "diagonal-reaching"])
def test_just_above_the_headroom_is_refused_naming_joint_speed_and_maximum(
    client, team, exercise_id
) -> None:
    j, peak, at_margin = _fastest(client, team.alice, exercise_id)
    speed = round(at_margin * 1.01, 4)
    r = _plan(client, team.alice, exercise_id, speed)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert f"{exercise_id}: {JOINT_WORDS[j]}: the exercise would move at up to " in detail, detail
    said = re.search(r"would move at up to ([0-9.]+)°/s \(from ", detail)
    assert said is not None and float(said[1]) == pytest.approx(speed * peak, abs=0.15)
    assert f"at most {ALLOWED_DEG_S:.1f}°/s is allowed" in detail
    assert f"of the {LIMIT_DEG_S:.0f}°/s safety limit" in detail


@pytest.mark.parametrize("exercise_id", ["elbow-flexion", "diagonal-reaching"])
def test_just_below_the_headroom_runs_a_whole_session_without_a_velocity_fault(
    client, team, exercise_id
) -> None:
    alice = team.alice
    _j, _peak, at_margin = _fastest(client, alice, exercise_id)
    r = _plan(client, alice, exercise_id, round(at_margin * 0.99, 4))
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    started = client.post(f"/api/v1/sessions/{sid}/start", headers=alice.headers)
    assert started.status_code == 200, started.text
    deadline = time.monotonic() + 300  # bounded: a fast session on a loaded machine
    s = started.json()
    while s["state"] in ("armed", "running") and time.monotonic() < deadline:
        time.sleep(0.1)
        s = client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json()
    assert s["state"] == "completed", s
    assert s["fault"] is None and s["progress"] == pytest.approx(1.0)
    events = client.get(f"/api/v1/sessions/{sid}/events", headers=alice.headers)
    assert events.status_code == 200, events.text
    kinds = [e["kind"] for e in events.json()["events"]]
    assert "start" in kinds and "complete" in kinds and "fault" not in kinds, kinds
