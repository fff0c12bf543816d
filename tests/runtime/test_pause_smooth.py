"""Pause and resume without a torque spike, in every therapy mode.

Issue 13's polish item "torque spikes at pause/resume": the reference was held within
one period, so its velocity stepped and the controller's velocity gains turned the
step into torque. Measured on main before the fix (a fast-clock Worker, elbow flexion
×3, ``rbf-ftsmc-pp``, paused 8 s in, mid-stroke; ``/tmp/meas/pause_spike.py`` of the
session): the largest torque change in one period over any joint was 15.2 N·m at the
pause (passive), 14.8 (assistive) and 36.5 (active), against 2.3, 2.4 and 5.2 N·m per
period in the second before while it ran. Now a pause brakes the reference (passive:
``control.references.RateRamp`` along the plan; assistive: ``AssistiveMode.halted``;
active: ``ActiveMode.hold_still``) and a resume takes it back up.

A fast-clock Worker ticked here (simulated time, deterministic).
"""

from __future__ import annotations

from multiprocessing import Pipe
from typing import Any

import numpy as np
import pytest

from app.runtime.spec import PlanItem, SessionSpec
from app.runtime.telemetry import FrameRing
from app.runtime.worker import Worker
from control.references import PAUSE_RAMP_S

BEFORE = 8000  # periods (1 ms) from start to the pause: mid-stroke of the 2nd repetition
PAUSED = 1500
AFTER = 1500
WINDOW = 500  # periods after a pause or a resume looked at


def _run(mode: str) -> dict[str, Any]:
    plant = {"kind": "sim"} if mode == "passive" else {"kind": "sim", "patient_capability": 1.0}
    spec = SessionSpec(
        session_id=1,
        mode=mode,
        plan=(PlanItem("elbow-flexion", repetitions=3),),
        controller="rbf-ftsmc-pp",
        clock="fast",
        plant=plant,
    )
    ring, (a, b) = FrameRing(7, capacity=1024), Pipe()
    taus: list[np.ndarray] = []
    refs: list[tuple[np.ndarray, np.ndarray]] = []
    states: list[str] = []
    try:
        w = Worker(a, spec, ring)
        w.idle = lambda s: w.clock.wait_until(w.clock.now() + s)  # simulated time
        w.handle({"cmd": "start"})
        update = w.ref.update

        def spy(t: float, dt: float, s: Any) -> Any:
            r = update(t, dt, s)
            refs.append((np.array(r.q, float), np.array(r.qd, float)))
            return r

        w.ref.update = spy  # type: ignore[method-assign]

        def run(n: int) -> None:
            for _ in range(n):
                w.tick()
                while b.poll():
                    b.recv()
                taus.append(np.array(w.loop.last_tau, float))
                states.append(w.state)

        run(BEFORE)
        pause = len(taus)
        w.handle({"cmd": "pause"})
        run(PAUSED)
        resume = len(taus)
        w.handle({"cmd": "resume"})
        run(AFTER)
        return {
            "tau": np.array(taus),
            "q": np.array([q for q, _ in refs[-len(taus) :]]),
            "qd": np.array([qd for _, qd in refs[-len(taus) :]]),
            "states": states,
            "pause": pause,
            "resume": resume,
            "fault": w.fault,
            "ref": w.ref,
        }
    finally:
        ring.close()
        a.close()
        b.close()


def _steps(x: np.ndarray) -> np.ndarray:
    """Largest change in one period over the joints, per period (len(x) − 1,)."""
    return np.abs(np.diff(x, axis=0)).max(axis=1)


@pytest.fixture(scope="module", params=["passive", "assistive", "active"])
def run(request: pytest.FixtureRequest) -> dict[str, Any]:
    return _run(request.param)


def test_a_pause_and_a_resume_change_the_torque_no_faster_than_running(run) -> None:
    assert run["fault"] is None
    p, r = run["pause"], run["resume"]
    assert run["states"][p] == "paused" and run["states"][r] == "running"
    d = _steps(run["tau"])
    running = d[p - 1000 : p - 1].max()  # the second before the pause
    assert d[p - 1 : p + WINDOW].max() <= running
    assert d[r - 1 : r + WINDOW].max() <= running


def test_the_reference_velocity_does_not_step_at_a_pause_or_a_resume(run) -> None:
    """A step would change q̇ by the speed itself in one period (as before the fix).
    Braking over a ramp of ``PAUSE_RAMP_S`` changes it by at most the plan's own
    acceleration plus the speed × 1.875 dt / PAUSE_RAMP_S (the smoothstep's peak slope)
    a period; the bound below is 2 instead of 1.875, far under a step's 1."""
    p, r = run["pause"], run["resume"]
    dqd = _steps(run["qd"])
    running = dqd[p - 1000 : p - 1].max()
    speed = np.abs(run["qd"][p - 1000 : p]).max()
    braking = running + speed * 2.0 * 1e-3 / PAUSE_RAMP_S
    assert speed > 0.1  # rad/s: it was moving
    assert dqd[p - 1 : p + WINDOW].max() <= braking
    assert dqd[r - 1 : r + WINDOW].max() <= braking


def test_paused_the_reference_comes_to_rest_and_stays(run) -> None:
    p, r = run["pause"], run["resume"]
    settled = p + 1000  # every mode's braking is over well within 1 s
    assert np.abs(run["qd"][settled:r]).max() < 1e-9
    assert np.ptp(run["q"][settled:r], axis=0).max() < 1e-9


def test_a_passive_pause_stops_on_the_plans_path_half_a_ramp_on() -> None:
    """Passive: the held pose is the plan's own at τ_p + PAUSE_RAMP_S / 2 (the ramp's
    ∫ of the rate), not a point off the path; resumed, the plan goes on from there."""
    out = _run("passive")
    ref, p, r = out["ref"], out["pause"], out["resume"]
    tau_p = (p - 1) * 1e-3  # the plan time of the last period before the pause
    want = ref.mode.trajectory.sample(tau_p + PAUSE_RAMP_S / 2).q
    np.testing.assert_allclose(out["q"][r - 1], want, atol=1e-9)
    # back on the plan's clock once the resume's ramp is over, behind it by the pause
    # (r − p periods: the two ramps' halves and the hold between them)
    last = len(out["q"]) - 1
    assert (last - r) * 1e-3 > PAUSE_RAMP_S
    want = ref.mode.trajectory.sample((last - (r - p)) * 1e-3).q
    np.testing.assert_allclose(out["q"][last], want, atol=1e-9)
