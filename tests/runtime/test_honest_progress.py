"""Completion, progress and repetitions follow what the measured arm did, in every mode
(``app.runtime.worker``, ``control.progress``): a session whose patient does not move
never says "completed, 100 %".

A fast-clock Worker ticked here (simulated time, deterministic) with the clinical law
and the simulated patient of the API's tests; ``patient_capability`` makes that patient
try to follow the plan (``plant.human.ExerciseFollowing``). Nothing here is about
wall-clock time.
"""

from __future__ import annotations

from typing import Any

import pytest

from app.runtime import worker
from app.runtime.spec import PlanItem

from .test_worker_record import Rig

PATIENT = {
    "patient": {"height_m": 1.72, "mass_kg": 70.0, "arm_side": "right", "mas_level": 1},
    "rom_lower_deg": (-30.0, -20.0, -60.0, 5.0, -70.0, -20.0, -40.0),
    "rom_upper_deg": (100.0, 120.0, 60.0, 110.0, 70.0, 15.0, 50.0),
}
PLAN = (PlanItem("elbow-flexion", repetitions=2),)


def run(mode: str, capability: float | None, assistance: float = 0.5) -> dict[str, Any]:
    """The session from start to its end (bounded); its last status."""
    plant: dict[str, Any] = {"kind": "sim"}
    if capability is not None:
        plant["patient_capability"] = capability
    rig = Rig("rbf-ftsmc-pp", mode, PLAN, plant=plant, assistance=assistance, **PATIENT)
    try:
        rig.cmd("start")
        for _ in range(200):  # ≤ 200 s of session time
            rig.ticks(1000)
            assert rig.w.state in ("running", "paused", "completed"), rig.w.fault
            if rig.w.state == "completed":
                break
        rig.ticks(10)
        assert rig.w.state == "completed"
        status = rig.w.status()
        sent = rig.statuses[-1]  # what the control process last published
        assert sent["state"] == "completed"
        for key in ("progress", "repetitions_done", "end_reason"):
            assert sent[key] == status[key], key
        # the record (the metrics stored with the session) says the same
        m = sent["metrics"]
        assert m["repetitions"] == sent["repetitions"] and m["progress"] == sent["progress"]
        assert m["end_reason"] == sent["end_reason"]
        return status
    finally:
        rig.close()


@pytest.fixture
def short_allowance(monkeypatch: pytest.MonkeyPatch) -> None:
    """A patient-led session's time allowance: the plan's nominal time, no more (the
    default's twice that + 10 s is through the API, ``tests/server``)."""
    monkeypatch.setattr(worker, "ALLOWANCE_FACTOR", 1.0)
    monkeypatch.setattr(worker, "ALLOWANCE_EXTRA_S", 0.0)


@pytest.mark.usefixtures("short_allowance")
@pytest.mark.parametrize("mode", ["active", "assistive"])
def test_a_patient_who_does_not_move_is_not_completed_100(mode: str) -> None:
    """Active: nothing moves the arm. Assistive without assistance: the robot brings the
    arm to the exercise's start, then waits for an effort that never comes."""
    s = run(mode, capability=0.0, assistance=0.0)
    assert s["repetitions_done"] == 0 and s["repetitions"]["done"] == [0]
    assert s["progress"] < 0.02
    assert "the time for the plan ran out" in s["end_reason"]
    assert "0 of 2 repetitions done" in s["end_reason"]


@pytest.mark.parametrize(
    ("mode", "assistance"), [("active", 0.5), ("assistive", 0.0), ("assistive", 0.5)]
)
def test_a_patient_who_moves_does_the_planned_repetitions(mode: str, assistance: float) -> None:
    s = run(mode, capability=1.0, assistance=assistance)
    assert s["repetitions"] == {"done": [2], "planned": [2], "total": 2, "planned_total": 2}
    assert s["repetitions_done"] == 2 and s["progress"] == 1.0
    assert s["end_reason"] is None
    # the patient pushed the arm through the plan: most of its positive work is theirs
    assert s["participation"] > 0.8 and s["metrics"]["participation"] == s["participation"]


@pytest.mark.usefixtures("short_allowance")
def test_half_a_movement_is_counted_as_half_a_movement() -> None:
    """Capability 0.5 in active mode: the elbow goes halfway (10° → 55°) and back, again
    and again: no repetition, and the progress says how far the first one got."""
    s = run("active", capability=0.5)
    assert s["repetitions_done"] == 0
    assert 0.05 < s["progress"] < 0.25  # half of the first of four strokes, about


def test_a_passive_session_counts_what_the_robot_did() -> None:
    s = run("passive", capability=None)
    assert s["repetitions_done"] == 2 and s["progress"] == 1.0 and s["end_reason"] is None
    assert s["participation"] == 0.0 and s["metrics"]["work_robot_j"] > 1.0  # all the robot's


def test_full_assistance_with_a_patient_who_does_not_move_is_the_robots_work() -> None:
    s = run("assistive", capability=0.0, assistance=1.0)
    assert s["repetitions_done"] == 2 and s["participation"] == 0.0 and s["effort_n"] == 0.0
