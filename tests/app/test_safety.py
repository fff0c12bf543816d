"""The safety layer inside the real loop, on the simulated plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.runner import ControlLoop, Recorder
from app.safety import FaultCode, Safety, SafetyConfig, SafetyState
from control.base import RefSample
from plant import Lifecycle, NaNSensor, PatientProfile, Push, SimConfig, SimulatedPlant, StaleSensor

from .conftest import FnRef, PDGravity

Q0 = np.radians([0.0, 40.0, 0.0, 60.0, 0.0, 0.0, 0.0])


def _loop(robot, disturbances=(), band=None, target=Q0, **safety_kw):
    plant = SimulatedPlant(robot, SimConfig(), PatientProfile(), disturbances, q0=Q0)
    ctrl = PDGravity(robot)
    safety = Safety(SafetyConfig.for_robot(robot, **safety_kw), robot, plant.dt)
    if callable(target):
        ref_fn = FnRef(target)
    else:
        fixed = RefSample(np.asarray(target, float), np.zeros(7), np.zeros(7))
        ref_fn = FnRef(lambda t, s: fixed)
    phi = (lambda t: np.full(7, band)) if band is not None else None
    rec = Recorder(7, 5000)
    loop = ControlLoop(plant, ctrl, ref_fn, safety=safety, phi=phi, recorder=rec)
    loop.start()
    return loop, plant, ctrl, safety


def test_estop_cuts_torque_within_one_period_and_latches(ets) -> None:
    loop, plant, _, safety = _loop(ets)
    loop.run(0.2)
    assert np.abs(plant.tau_applied).max() > 1.0  # holding the arm up
    safety.estop(loop.t, "therapist")
    loop.cycle()  # the very next period
    assert safety.state is SafetyState.TORQUE_OFF
    assert plant.lifecycle is Lifecycle.CONFIGURED  # torque disabled, brakes on
    assert np.all(plant.tau_applied == 0.0)
    assert np.all(loop.last_tau == 0.0)
    assert safety.fault is not None and safety.fault.code is FaultCode.ESTOP
    for _ in range(50):  # latched: stays off, the arm does not move
        loop.cycle()
    assert safety.torque_off and plant.lifecycle is Lifecycle.CONFIGURED


def test_rearm_never_restarts_motion(ets) -> None:
    loop, plant, _, safety = _loop(ets)
    loop.run(0.1)
    safety.estop(loop.t)
    loop.cycle()
    q_stop = plant.q.copy()
    safety.rearm()
    assert safety.ok
    assert plant.lifecycle is Lifecycle.CONFIGURED  # still off until a start
    assert np.allclose(plant.q, q_stop)


def test_nan_sensor_turns_torque_off_at_once(ets) -> None:
    loop, plant, _, safety = _loop(ets, [NaNSensor(0.1, 0.05, (3,))])
    loop.run(1.0)
    assert safety.fault is not None and safety.fault.code is FaultCode.SENSOR_NAN
    assert safety.fault.message == "Elbow: its sensor reports an invalid value"
    assert safety.fault.t == pytest.approx(0.1, abs=2e-3)
    assert safety.torque_off and np.all(plant.tau_applied == 0.0)
    assert np.isfinite(loop.last_tau).all()


def test_stale_sensor_faults_after_n_periods(ets) -> None:
    loop, _, _, safety = _loop(ets, [StaleSensor(0.1, 0.5)])
    loop.run(1.0)
    assert safety.fault is not None and safety.fault.code is FaultCode.SENSOR_STALE
    assert safety.fault.t == pytest.approx(0.1 + 5e-3, abs=2e-3)


def test_leaving_the_range_of_motion_holds_then_turns_torque_off(ets) -> None:
    hi = ets.upper.copy()
    hi[3] = math.radians(70.0)  # the patient's elbow ROM ends at 70°
    speed = math.radians(20.0)  # a (buggy) reference ramping past it at 20°/s

    def ramp(t, s):
        q, qd = Q0.copy(), np.zeros(7)
        q[3], qd[3] = Q0[3] + speed * t, speed
        return RefSample(q, qd, np.zeros(7))

    loop, plant, _, safety = _loop(ets, target=ramp, upper=hi, hold_s=0.3)
    states = []
    for _ in range(2500):
        loop.cycle()
        states.append(safety.state)
    assert safety.fault is not None and safety.fault.code is FaultCode.POSITION_LIMIT
    assert safety.fault.message.startswith("Elbow: ") and "to 70°" in safety.fault.message
    assert safety.fault.reason is not None and safety.fault.reason.params["hi"] == 70
    assert SafetyState.HOLDING in states and states[-1] is SafetyState.TORQUE_OFF
    hold_samples = states.count(SafetyState.HOLDING)
    assert hold_samples == pytest.approx(300, abs=2)  # hold_s at 1 kHz
    assert math.degrees(plant.q[3]) < 70.0 + 3.0 + 1.0  # caught within the margin


def test_controlled_hold_keeps_the_arm_still(ets) -> None:
    loop, plant, ctrl, safety = _loop(ets, hold_s=0.5)
    loop.run(0.3)
    q_fault = plant.q.copy()
    safety.trip(FaultCode.SUPERVISOR, "test", loop.t)
    ctrl.override = np.zeros(7)  # the controller gives up; the hold must not
    for _ in range(400):
        loop.cycle()
    assert safety.state is SafetyState.HOLDING
    assert np.abs(plant.q - q_fault).max() < math.radians(3.0)


def test_sustained_band_violation_faults_but_a_brief_one_does_not(ets) -> None:
    # PD + robot-only gravity leaves < 1° of steady error with the patient's arm
    band = math.radians(2.5)
    brief = Push(0.2, 0.1, [0, -30.0, 0, 0, 0, 0, 0], ramp=0.04)  # ~0.1 s outside
    loop, _, _, safety = _loop(ets, [brief], band=band)
    loop.run(1.0)
    assert safety.band_violation_samples > 0 and safety.ok
    long = Push(0.2, 0.8, [0, -15.0, 0, 0, 0, 0, 0], ramp=0.04)
    loop, _, _, safety = _loop(ets, [long], band=band)
    loop.run(1.5)
    assert safety.fault is not None and safety.fault.code is FaultCode.BAND_VIOLATION
    assert (
        safety.fault.message.startswith("Shoulder flexion: ") and "200 ms" in safety.fault.message
    )


def test_torque_is_clamped_and_nonfinite_output_trips(ets) -> None:
    loop, plant, ctrl, safety = _loop(ets)
    ctrl.override = np.full(7, 1e6)
    loop.cycle()
    assert np.allclose(loop.last_tau, ets.effort)
    ctrl.override = np.full(7, np.nan)
    loop.cycle()
    assert safety.fault is not None and safety.fault.code is FaultCode.CONTROLLER_OUTPUT
    assert np.isfinite(plant.tau_applied).all()


def test_deadline_overruns_trip_on_a_long_stall_or_many_misses(ets) -> None:
    _, _, _, safety = _loop(ets)
    for k in range(40):  # 40 isolated single misses in one second: tolerated
        safety.deadline(1, k * 0.02)
    assert safety.ok
    for k in range(12):  # then 12 more within the same second: > 50
        safety.deadline(1, 0.8 + k * 1e-3)
    assert safety.fault is not None and safety.fault.code is FaultCode.DEADLINE
    assert "within one second" in safety.fault.message
    _, _, _, safety = _loop(ets)
    safety.deadline(19, 1.0)  # a 19 ms overrun: still under the 20 ms gap
    assert safety.ok
    safety.deadline(25, 2.0)
    assert safety.fault is not None and "stalled for 25 ms" in safety.fault.message


def test_loop_skips_missed_slots_instead_of_bursting(ets) -> None:
    """After a stall the loop resumes on its phase, one cycle per period."""
    from app.runner import ControlLoop

    class StallClock:
        def __init__(self) -> None:
            self.now_s, self.waits = 0.0, []

        def now(self) -> float:
            return self.now_s

        def wait_until(self, deadline: float) -> float:
            self.waits.append(deadline)
            self.now_s = max(self.now_s, deadline)
            return self.now_s

    robot = ets
    plant = SimulatedPlant(robot, SimConfig(), PatientProfile(), q0=Q0)
    fixed = RefSample(Q0, np.zeros(7), np.zeros(7))
    clock = StallClock()
    loop = ControlLoop(plant, PDGravity(robot), FnRef(lambda t, s: fixed), clock=clock)
    loop.start()
    loop.cycle()
    clock.now_s += 0.0075  # the process was descheduled for 7.5 ms
    loop.cycle()
    loop.cycle()
    assert loop.stats.missed == 7
    assert np.allclose(np.diff(clock.waits), [0.008, 0.001], atol=1e-12)
    # the stalled cycle is one 7.5 ms late cycle, against its own deadline
    assert loop.stats.lateness_max_s == pytest.approx(0.0075, abs=1e-6)


# ---------------------------------------------------------------- live limits
def _state(q_deg, seq: int = 1):
    from plant import JointState

    q = np.radians(np.asarray(q_deg, float))
    return JointState(seq * 1e-3, q, np.zeros(7), np.zeros(7), np.zeros(3), seq=seq)


def test_tighten_narrows_only_and_reports_what_applies(ets) -> None:
    safety = Safety(SafetyConfig.for_robot(ets), ets, 1e-3)
    lo0, hi0 = safety.config.lower.copy(), safety.config.upper.copy()
    new_lo, new_hi = lo0.copy(), hi0.copy()
    new_lo[1] = lo0[1] - 0.2  # J2 wider below: ignored
    new_lo[3] = lo0[3] + 0.2  # J4 narrower below: applies
    new_hi[3] = math.radians(40.0)  # J4 narrower above: applies
    new_hi[6] = hi0[6] + 0.3  # J7 wider above: ignored
    lo, hi = safety.tighten(new_lo, new_hi)
    assert lo[1] == lo0[1] and hi[6] == hi0[6]  # widening waits for the next session
    assert lo[3] == pytest.approx(lo0[3] + 0.2) and hi[3] == pytest.approx(math.radians(40))
    assert np.array_equal(safety.config.lower, lo) and np.array_equal(safety.config.upper, hi)
    # a later, wider edit cannot undo the narrowing
    lo2, hi2 = safety.tighten(lo0, hi0)
    assert np.array_equal(lo2, lo) and np.array_equal(hi2, hi)
    with pytest.raises(ValueError):
        safety.tighten(lo0[:3], hi0)
    with pytest.raises(ValueError):
        safety.tighten(np.full(7, np.nan), hi0)


def test_a_tightened_limit_is_checked_from_the_next_sample(ets) -> None:
    safety = Safety(SafetyConfig.for_robot(ets), ets, 1e-3)
    q = [0.0, 40.0, 0.0, 42.0, 0.0, 0.0, 0.0]  # J4 at 42°
    safety.check(0.001, _state(q, 1))
    assert safety.ok
    upper = safety.config.upper.copy()
    upper[3] = math.radians(40.0)
    safety.tighten(safety.config.lower, upper)
    safety.check(0.002, _state(q, 2))  # 2° past 40°: inside the 3° margin
    assert safety.ok
    q[3] = 43.5
    safety.check(0.003, _state(q, 3))
    assert safety.fault is not None and safety.fault.code is FaultCode.POSITION_LIMIT
    assert safety.fault.joint == 3
    assert safety.fault.message == "Elbow: 43.5° is outside its range of motion of 0° to 40°"
    assert safety.state is SafetyState.HOLDING  # held where it is, then braked


def test_tightening_below_the_arm_holds_it_where_it_is(ets) -> None:
    """Inside the real loop: J4 at 60°, its upper limit narrowed to 40°. The arm is not
    driven towards 40°: it moves exactly as in any protective stop from the same
    moment (held where it is, then braked)."""
    runs = []
    for narrowed in (True, False):
        loop, plant, _, safety = _loop(ets)
        loop.run(0.3)
        q_before = plant.q.copy()
        if narrowed:
            upper = safety.config.upper.copy()
            upper[3] = math.radians(40.0)
            safety.tighten(safety.config.lower, upper)
        else:
            safety.trip(FaultCode.SUPERVISOR, "the same stop, for comparison", loop.t)
        qs = []
        for _ in range(int(safety.config.hold_s / plant.dt) + 50):
            loop.cycle()
            qs.append(plant.q.copy())
        assert safety.fault is not None and safety.torque_off
        assert plant.lifecycle is Lifecycle.CONFIGURED
        runs.append((np.array(qs), safety.fault))
    (narrowed_q, fault), (stopped_q, _) = runs
    assert fault.code is FaultCode.POSITION_LIMIT and fault.joint == 3
    assert np.allclose(narrowed_q, stopped_q, atol=1e-9)
    assert np.abs(narrowed_q - q_before).max() < math.radians(3.0)  # as the hold test
