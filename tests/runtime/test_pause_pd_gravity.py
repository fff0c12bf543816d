"""Pausing a ``pd-gravity`` session early faults it: the known bug, pinned down.

A fast-clock Worker ticked here (simulated time, deterministic). Paused 0.5 s after
start (during the approach, J4 at 58.8°), the held arm settles with a static J4 error
of 0.79° (PD + the device's gravity: the patient's arm is not in the controller's
model, by design); the safety layer's band φ(t) keeps shrinking to φf = 0.57° and,
200 ms after it passes below the error, the paused session faults ("J4 tracking error
stayed outside its performance band for 200 ms", 1.6 s into the pause). Running, the
same arm moves on before φ is that narrow; paused at 3 s or 6 s, it holds inside.
``computed-torque`` paused at the same moment faults the same way (J6, 0.5 s into the
pause); ``rbf-ftsmc-pp``, which enforces the band, holds.

The envelope is a reporting yardstick for the baselines (``control.gains``: "the
others only report band violations against it"), but ``app.safety`` faults on it for
every controller. Marked ``xfail(strict=True)``: the fix (a safety band for the
baselines that does not shrink below their expected static error, or no band fault
for controllers that do not enforce it) is the safety layer's owners' choice; this
test passes then, and the marker must go.
"""

from __future__ import annotations

from multiprocessing import Pipe

import pytest

from app.runtime.spec import PlanItem, SessionSpec
from app.runtime.telemetry import FrameRing
from app.runtime.worker import Worker


def _paused_state(controller: str, pause_after_ticks: int, paused_ticks: int) -> tuple[str, str]:
    spec = SessionSpec(
        session_id=1,
        mode="passive",
        plan=(PlanItem("elbow-flexion", repetitions=3),),
        controller=controller,
        clock="fast",
    )
    ring, (a, b) = FrameRing(7, capacity=1024), Pipe()
    try:
        w = Worker(a, spec, ring)
        w.idle = lambda s: w.clock.wait_until(w.clock.now() + s)  # simulated time
        w.handle({"cmd": "start"})
        for _ in range(pause_after_ticks):
            w.tick()
        w.handle({"cmd": "pause"})
        for _ in range(paused_ticks):
            w.tick()
            while b.poll():
                b.recv()
            if w.state != "paused":
                break
        return w.state, w.fault or ""
    finally:
        ring.close()
        a.close()
        b.close()


def test_a_pd_gravity_session_paused_later_holds() -> None:
    assert _paused_state("pd-gravity", 3000, 5000) == ("paused", "")


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="the safety band faults a baseline's static error once φ(t) shrinks below it",
)
@pytest.mark.parametrize("controller", ["pd-gravity", "computed-torque"])
def test_a_baseline_session_paused_during_the_approach_holds(controller: str) -> None:
    assert _paused_state(controller, 500, 5000) == ("paused", "")


def test_the_prescribed_performance_controller_paused_during_the_approach_holds() -> None:
    assert _paused_state("rbf-ftsmc-pp", 500, 5000) == ("paused", "")
