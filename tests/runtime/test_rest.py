"""Rest between repetitions (``rest_s`` per plan item): the arm holds still at the
exercise's start pose, the rest counts neither as movement nor as tracking error, and
the status says ``resting`` (``app.runtime.worker``). A fast-clock Worker ticked here:
simulated time, deterministic."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.runtime.spec import PlanItem

from .test_honest_progress import PATIENT
from .test_worker_record import Rig

REST_S = 2.0


def session(mode: str, rest_s: float, capability: float | None = None) -> dict[str, Any]:
    """Run a 2-repetition elbow flexion to its end, recording each period: whether it
    rested, the reference, and the last status."""
    plant: dict[str, Any] = {"kind": "sim"}
    if capability is not None:
        plant["patient_capability"] = capability
    plan = (PlanItem("elbow-flexion", repetitions=2, rest_s=rest_s),)
    rig = Rig("rbf-ftsmc-pp", mode, plan, plant=plant, **PATIENT)
    resting, refs, left = [], [], []
    try:
        rig.cmd("start")
        for _ in range(120_000):  # ≤ 120 s of session time
            rig.ticks(1)
            assert rig.w.state in ("running", "completed"), rig.w.fault
            if rig.w.state == "completed":
                break
            resting.append(rig.w.ref.resting)
            refs.append(rig.w.ref._last.q.copy())
            left.append(rig.w.ref.rest_left())
        assert rig.w.state == "completed"
        return {
            "resting": np.array(resting),
            "ref": np.array(refs),
            "left": left,
            "status": rig.w.status(),
            "start": rig.w.ref.paths[0].start,
        }
    finally:
        rig.close()


@pytest.mark.parametrize(
    ("mode", "capability"), [("passive", None), ("assistive", None), ("active", 1.0)]
)
def test_the_arm_rests_still_at_the_start_between_repetitions(mode, capability) -> None:
    run = session(mode, REST_S, capability)
    rest = run["resting"]
    edges = np.flatnonzero(np.diff(rest.astype(int)))
    assert len(edges) == 2, edges  # one rest: between the two repetitions, not after
    a, b = edges[0] + 1, edges[1] + 1
    assert (b - a) * 1e-3 == pytest.approx(REST_S, abs=0.01)
    held = run["ref"][a + 300 : b]  # braked to rest (active: within 0.3 s), then still
    assert np.ptp(held, axis=0).max() < 1e-4
    assert np.abs(held[-1] - run["start"]).max() < np.radians(5.0)  # at the start pose
    assert run["left"][a] == pytest.approx(REST_S, abs=0.01) and run["left"][b - 1] < 0.01
    s = run["status"]
    assert s["repetitions_done"] == 2 and s["progress"] == 1.0


def test_a_rest_is_not_tracking_error_nor_movement() -> None:
    """The metrics cover the moving time only: with a rest, the same duration as without."""
    moving = session("passive", 0.0)["status"]["metrics"]
    rested = session("passive", REST_S)["status"]["metrics"]
    assert rested["duration"] == pytest.approx(moving["duration"], abs=0.05)
    assert rested["samples"] == pytest.approx(moving["samples"], abs=50)
