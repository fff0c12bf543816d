"""The velocity limit acts on a filtered estimate (the mean of the last 10 fresh
samples, ``app.safety``): noise on a validated plan does not trip it; a real
overspeed does, within 10 ms (the requirement is 20 ms). Synthetic samples at 1 kHz,
no clock at all."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.safety import FaultCode, Safety, SafetyConfig
from plant import JointState, Robot

DT = 1e-3
ELBOW = 3
Q = np.radians([0.0, 40.0, 0.0, 60.0, 0.0, 0.0, 0.0])
REF_DEG_S = 67.5  # elbow-flexion at speed 2: passes validation (limit 90°/s)


def _safety(robot: Robot) -> Safety:
    return Safety(SafetyConfig.for_robot(robot), robot, DT)


def _feed(safety: Safety, elbow_deg_s: np.ndarray) -> int | None:
    """Samples of elbow velocity [°/s], one per period; the sample index that tripped."""
    for k, v in enumerate(elbow_deg_s):
        qd = np.zeros(7)
        qd[ELBOW] = math.radians(float(v))
        safety.check(k * DT, JointState(k * DT, Q, qd, np.zeros(7), seq=k + 1))
        if safety.fault is not None:
            return k
    return None


def _noisy_movement(seed: int, n: int, noise: float, spikes: int) -> np.ndarray:
    """67.5°/s ± uniform ``noise`` [°/s], with ``spikes`` bursts of 1–4 samples at
    88–96°/s (as read over the robot link), at least 10 samples apart."""
    rng = np.random.default_rng(seed)
    v = REF_DEG_S + rng.uniform(-noise, noise, n)
    starts = rng.choice(np.arange(0, n - 4, 14), size=spikes, replace=False)
    for s in starts:
        v[s : s + rng.integers(1, 5)] = rng.uniform(88.0, 96.0)
    return v


def test_the_noise_that_tripped_one_sample_checks_no_longer_trips(ets: Robot) -> None:
    v = _noisy_movement(seed=1, n=5000, noise=8.0, spikes=100)
    limit = math.degrees(ets.velocity_limit[ELBOW])
    assert limit == pytest.approx(90.0)
    assert (np.abs(v) > limit).sum() > 100  # a one-sample check trips at once
    safety = _safety(ets)
    assert _feed(safety, v) is None and safety.ok
    # the estimate is the movement's speed, within the noise
    assert math.degrees(safety.velocity_estimate[ELBOW]) == pytest.approx(REF_DEG_S, abs=15)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    noise=st.floats(0.0, 8.0),
    spikes=st.integers(0, 60),
    sign=st.sampled_from([1.0, -1.0]),
)
def test_bounded_noise_and_short_spikes_never_trip(
    ets: Robot, seed: int, noise: float, spikes: int, sign: float
) -> None:
    # worst case in any 10-sample window: 4 samples at 96, 6 at 75.5 → 83.7°/s < 90
    v = sign * _noisy_movement(seed, 1000, noise, spikes)
    assert _feed(_safety(ets), v) is None


@settings(max_examples=60, deadline=None)
@given(
    v0=st.floats(0.0, REF_DEG_S),
    v1=st.floats(95.0, 400.0),
    step_at=st.integers(0, 300),
    seed=st.integers(0, 2**32 - 1),
    sign=st.sampled_from([1.0, -1.0]),
)
def test_a_real_overspeed_trips_within_10_ms(
    ets: Robot, v0: float, v1: float, step_at: int, seed: int, sign: float
) -> None:
    rng = np.random.default_rng(seed)
    v = np.concatenate([np.full(step_at, v0), np.full(40, v1)]) + rng.uniform(-2, 2, step_at + 40)
    safety = _safety(ets)
    k = _feed(safety, sign * v)
    assert k is not None and step_at <= k < step_at + 10  # ≤ 10 ms at 1 kHz (< 20 ms)
    assert safety.fault is not None and safety.fault.code is FaultCode.VELOCITY_LIMIT
    assert safety.fault.joint == ELBOW and safety.fault.message.startswith("Elbow: moving at ")
    assert "exceeds the limit 90°/s" in safety.fault.message


def test_a_step_trips_when_the_mean_crosses_the_limit(ets: Robot) -> None:
    """67.5 → 100°/s: the mean of 10 passes 90°/s at the 7th sample over (docstring)."""
    k = _feed(_safety(ets), np.concatenate([np.full(50, REF_DEG_S), np.full(20, 100.0)]))
    assert k == 50 + 6


def test_stale_samples_do_not_fill_the_window_and_rearm_empties_it(ets: Robot) -> None:
    safety = _safety(ets)
    fast = np.zeros(7)
    fast[ELBOW] = math.radians(120.0)
    for k in range(3):  # the same sample again and again is not three samples
        safety.check(k * DT, JointState(k * DT, Q, fast, np.zeros(7), seq=1))
    assert safety.ok and math.degrees(safety.velocity_estimate[ELBOW]) == pytest.approx(12.0)
    for k in range(3, 11):  # fresh ones are: 8 of 10 at 120°/s → a mean of 96 trips
        safety.check(k * DT, JointState(k * DT, Q, fast, np.zeros(7), seq=k))
    assert safety.fault is not None and safety.fault.code is FaultCode.VELOCITY_LIMIT
    safety.rearm()
    assert np.all(safety.velocity_estimate == 0.0)
    slow = np.zeros(7)
    slow[ELBOW] = math.radians(30.0)
    safety.check(1.0, JointState(1.0, Q, slow, np.zeros(7), seq=100))
    assert safety.ok  # the old overspeed is not carried into the new start


def test_the_running_mean_does_not_drift(ets: Robot) -> None:
    safety = _safety(ets)
    rng = np.random.default_rng(0)
    v = rng.uniform(-85.0, 85.0, 20003)
    assert _feed(safety, v) is None
    assert math.degrees(safety.velocity_estimate[ELBOW]) == pytest.approx(v[-10:].mean(), abs=1e-9)


# ---------------------------------------------------------------- on the simulated arm
Q_LOW = np.radians([0.0, 40.0, 0.0, 30.0, 0.0, 0.0, 0.0])


def _arm(robot: Robot, noise: float, disturbances=()):  # type: ignore[no-untyped-def]
    from app.runner import ControlLoop
    from plant import PatientProfile, SimConfig, SimulatedPlant

    from .conftest import FnRef, PDGravity

    speed = math.radians(REF_DEG_S)

    def ramp(t: float, s: JointState):  # type: ignore[no-untyped-def]
        from control.base import RefSample

        q, qd = Q_LOW.copy(), np.zeros(7)
        q[ELBOW] += speed * min(t, 1.0)
        qd[ELBOW] = speed if t < 1.0 else 0.0
        return RefSample(q, qd, np.zeros(7))

    cfg = SimConfig(noise_std_rad=noise, seed=2)
    plant = SimulatedPlant(robot, cfg, PatientProfile(), disturbances, q0=Q_LOW)
    safety = Safety(SafetyConfig.for_robot(robot), robot, DT)
    loop = ControlLoop(plant, PDGravity(robot), FnRef(ramp), safety=safety)
    loop.start()
    return loop, plant, safety


def test_a_noisy_encoder_on_a_validated_movement_does_not_fault(ets: Robot) -> None:
    """Encoder noise (σ 0.2 mrad, ~8 counts) on a 67.5°/s elbow movement: single samples
    read up to ~97°/s while the arm itself stays under 90°/s."""
    loop, plant, safety = _arm(ets, noise=2e-4)
    limit = ets.velocity_limit[ELBOW]
    over, true_max = 0, 0.0
    for _ in range(1200):
        loop.cycle()
        assert loop.last_state is not None
        over += int(abs(loop.last_state.qd[ELBOW]) > limit)
        true_max = max(true_max, abs(plant.qd[ELBOW]))
    assert over >= 1  # a one-sample check would have faulted
    assert true_max < limit  # and the arm never went over the limit
    assert safety.ok, safety.fault


def test_a_real_overspeed_of_the_arm_faults_within_20_ms(ets: Robot) -> None:
    from plant import Push

    shove = Push(0.3, 0.4, [0, 0, 0, 60.0, 0, 0, 0], ramp=0.01)  # a strong pull on the elbow
    loop, plant, safety = _arm(ets, noise=0.0, disturbances=[shove])
    limit = ets.velocity_limit[ELBOW]
    t_over = None
    for _ in range(1500):
        loop.cycle()
        if t_over is None and abs(plant.qd[ELBOW]) > limit:
            t_over = loop.t
        if safety.fault is not None:
            break
    assert t_over is not None, "the push did not drive the elbow over the limit"
    assert safety.fault is not None and safety.fault.code is FaultCode.VELOCITY_LIMIT
    assert safety.fault.t - t_over <= 0.020
