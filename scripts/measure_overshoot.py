"""How far the tracked arm's speed goes past its reference's: the figures behind
``app.runtime.plan.REFERENCE_SPEED_FRACTION``.

Every exercise of the library (the 7-joint ones), played once in a real session's
control loop (``app.runtime.worker.Worker``, ``fast`` clock: simulated time, ticked
here) on the simulated arm, at the plan speed that brings its reference's fastest
joint to ``fraction`` × the velocity limit (at most the API's 4×). Per run: the
reference's peak and the peak of the velocity the safety layer checks (the mean of
the last 10 measured samples, ``Safety.velocity_estimate``), on the fastest joint, and
the largest ``measured peak − reference peak`` over the joints the plan moves faster
than 30°/s; and the session's end (a velocity fault says so).

    .venv/bin/python scripts/measure_overshoot.py 0.8,0.85,0.9
    .venv/bin/python scripts/measure_overshoot.py 0.8 --controller pd-gravity \\
        --patient '{"mass_kg": 110, "height_m": 1.95, "mas_level": 3}'
"""

from __future__ import annotations

import argparse
import json
from multiprocessing import Pipe

import numpy as np

from app.runtime.spec import PlanItem, SessionSpec
from app.runtime.telemetry import FrameRing
from app.runtime.worker import Worker
from control.references import Limits, validate_reference
from control.trajectories import EXERCISES, make_exercise
from plant import PatientProfile, load_robot

MOVED_DEG_S = 30.0  # a joint the plan moves faster than this counts for the overshoot


def run(exercise_id: str, speed: float, controller: str, patient: dict) -> dict:
    spec = SessionSpec(
        session_id=1,
        mode="passive",
        plan=(PlanItem(exercise_id, 1, speed),),
        controller=controller,
        clock="fast",
        patient=patient,
    )
    ring, (a, b) = FrameRing(7, capacity=1024), Pipe()
    try:
        w = Worker(a, spec, ring)
        w.idle = lambda s: w.clock.wait_until(w.clock.now() + s)  # simulated time
        w.handle({"cmd": "start"})
        meas, ref = np.zeros(7), np.zeros(7)  # peaks [°/s]
        for _ in range(200_000):  # bounded: 200 s of simulated time
            if w.state != "running":
                break
            w.tick()
            while b.poll():
                b.recv()
            r = w.ref._last
            if r is not None:
                np.maximum(meas, np.degrees(np.abs(w.safety.velocity_estimate)), out=meas)
                np.maximum(ref, np.degrees(np.abs(r.qd)), out=ref)
        return {"meas": meas, "ref": ref, "state": w.state, "fault": w.fault}
    finally:
        ring.close()
        a.close()
        b.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("fractions", help="comma-separated shares of the velocity limit")
    ap.add_argument("--controller", default="rbf-ftsmc-pp")
    ap.add_argument("--patient", default="{}", help="PatientProfile fields, JSON")
    a = ap.parse_args()
    patient = json.loads(a.patient)
    robot = load_robot("ets-marse", PatientProfile(**patient))
    limit = float(np.degrees(robot.velocity_limit).min())
    worst: tuple[float, str] = (-np.inf, "")
    for eid, ex in EXERCISES.items():
        if ex.dof != robot.n:
            continue
        cycle = make_exercise(eid, robot)
        peak1 = validate_reference(cycle, Limits.for_patient(robot), robot, 0.005).peak_speed
        for frac in (float(f) for f in a.fractions.split(",")):
            speed = min(4.0, frac * limit / float(np.degrees(peak1).max()))
            r = run(eid, speed, a.controller, patient)
            meas, ref = r["meas"], r["ref"]
            j = int(np.argmax(ref))
            moved = ref > MOVED_DEG_S
            over = np.where(moved, meas - ref, -np.inf)
            k = int(np.argmax(over))
            line = (
                f"{eid:18s} {frac:.2f} speed {speed:5.3f}: J{j + 1} reference {ref[j]:5.1f} "
                f"measured {meas[j]:5.1f}°/s; worst J{k + 1} {over[k]:+5.2f}°/s "
                f"({ref[k]:.1f} → {meas[k]:.1f}); highest measured {meas.max():5.1f}°/s "
                f"(J{int(np.argmax(meas)) + 1}); {r['state']} {r['fault'] or ''}"
            )
            print(line, flush=True)
            if over[k] > worst[0]:
                worst = (float(over[k]), f"{eid} at {frac:.2f}, J{k + 1}")
    print(f"worst overshoot {worst[0]:+.2f}°/s: {worst[1]}")


if __name__ == "__main__":
    main()
