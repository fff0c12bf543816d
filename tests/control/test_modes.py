"""Therapy modes as reference generators, on the real ``SimulatedPlant`` with the
simulated patient's voluntary handle force.

The tracking controller here is a joint-space PD plus gravity of the robot *with the
patient's arm* (``tau = G(q) + Kp (qd − q) + Kd (q̇d − q̇)``): the real controllers
are written elsewhere, and these tests are about the references, not the law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from control.base import InvalidGain, RefSample
from control.modes import ActiveMode, AssistiveMode, PassiveMode, ReferenceGenerator
from control.references import Limits, approach, patient_model
from control.trajectories import Trajectory, make_exercise
from plant import JointState, PatientProfile, Robot, SimConfig, SimulatedPlant, load_robot

PATIENT = PatientProfile(height_m=1.75, mass_kg=75.0)
KP = np.array([400.0, 400.0, 200.0, 200.0, 50.0, 50.0, 50.0])  # [N·m/rad]
KD = np.array([10.0, 10.0, 5.0, 5.0, 1.0, 1.0, 1.0])  # [N·m·s/rad]
REACH = np.radians([0, 40, 0, 90, 0, 0, 0])  # arm raised forward, elbow at 90°
DT = 1e-3


@pytest.fixture(scope="module")
def ets() -> Robot:
    return load_robot("ets-marse")


@pytest.fixture(scope="module")
def model(ets: Robot) -> Robot:
    return patient_model(ets, PATIENT)


@pytest.fixture(scope="module")
def limits(ets: Robot) -> Limits:
    return Limits.for_patient(ets)


@dataclass
class Run:
    t: np.ndarray  # (m,)
    q: np.ndarray  # (m, n) measured
    x: np.ndarray  # (m, 3) measured handle
    ref_q: np.ndarray  # (m, n)
    ref_qd: np.ndarray
    ref_qdd: np.ndarray


def simulate(
    ets: Robot,
    model: Robot,
    mode: ReferenceGenerator,
    q0: np.ndarray,
    seconds: float,
    force: np.ndarray | None = None,
    target: np.ndarray | None = None,
    every: int = 1,
) -> Run:
    plant = SimulatedPlant(ets, SimConfig(), patient=PATIENT, q0=q0)
    plant.configure()
    plant.activate()
    assert plant.human is not None
    if force is not None:
        plant.human.set_force(force)
    if target is not None:
        plant.human.set_target(target)
    state = plant.read()
    mode.reset(state)
    rows: list[tuple[float, np.ndarray, np.ndarray, RefSample]] = []
    for k in range(round(seconds / DT)):
        ref = mode.update(state.t, DT, state)
        if k % every == 0:
            rows.append((state.t, state.q, ets.fk(state.q, "handle"), ref))
        tau = model.gravity(state.q) + KP * (ref.q - state.q) + KD * (ref.qd - state.qd)
        state = plant.step(tau)
    rows.append((state.t, state.q, ets.fk(state.q, "handle"), ref))
    return Run(
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]),
        np.array([r[3].q for r in rows]),
        np.array([r[3].qd for r in rows]),
        np.array([r[3].qdd for r in rows]),
    )


def fake_state(t: float, q: np.ndarray, force: np.ndarray | None = None) -> JointState:
    n = q.size
    f = np.zeros(3) if force is None else np.asarray(force, float)
    return JointState(t, q.copy(), np.zeros(n), np.zeros(n), f)


# ---------------------------------------------------------------------- passive


def test_passive_mode_plays_the_trajectory_on_the_session_clock(ets: Robot, model: Robot) -> None:
    ref = approach(make_exercise("elbow-flexion", ets), REACH)
    mode = PassiveMode(ref)
    mode.reset(fake_state(12.5, REACH))
    for tau in (0.0, 1.0, 3.3, ref.duration - 0.1):
        got = mode.update(12.5 + tau, DT, fake_state(12.5 + tau, REACH))
        want = ref.sample(tau)
        np.testing.assert_allclose(got.q, want.q, atol=1e-12)
        np.testing.assert_allclose(got.qd, want.qd, atol=1e-12)
        np.testing.assert_allclose(got.qdd, want.qdd, atol=1e-12)
    assert not mode.done
    mode.update(12.5 + ref.duration, DT, fake_state(0.0, REACH))
    assert mode.done
    # and the arm follows it on the plant
    run = simulate(ets, model, PassiveMode(ref), REACH, 3.0)
    assert np.max(np.abs(run.q - run.ref_q)) < 0.02
    assert np.linalg.norm(run.x[-1] - run.x[0]) > 0.05  # the approach moved the arm


# ---------------------------------------------------------------------- active


@pytest.mark.parametrize(
    "push",
    [np.array([0.0, 10.0, 0.0]), np.array([0.0, -10.0, 0.0]), np.array([0.0, 0.0, 10.0])],
    ids=["left", "right", "up"],
)
def test_active_patient_who_pushes_moves_the_arm_that_way(
    ets: Robot, model: Robot, limits: Limits, push: np.ndarray
) -> None:
    run = simulate(ets, model, ActiveMode(ets, limits), REACH, 1.5, force=push)
    moved = run.x[-1] - run.x[0]
    u = push / np.linalg.norm(push)
    assert moved @ u > 0.15  # [m] about (10 − 1) N / 60 N·s/m × 1.5 s
    assert moved @ u / np.linalg.norm(moved) > 0.99  # in the push direction
    assert np.max(np.abs(run.q - run.ref_q)) < 0.05  # the arm tracks the reference
    assert np.all(run.ref_q >= limits.lower) and np.all(run.ref_q <= limits.upper)


def test_active_patient_who_does_not_push_is_held(ets: Robot, model: Robot, limits: Limits) -> None:
    run = simulate(ets, model, ActiveMode(ets, limits), REACH, 2.0)
    assert np.all(run.ref_q == run.ref_q[0])  # the reference does not drift at all
    np.testing.assert_allclose(run.ref_q[0], REACH, atol=1e-5)  # starts at the arm
    assert np.max(np.linalg.norm(run.x - run.x[0], axis=1)) < 1e-3  # [m]


def test_active_ignores_forces_inside_the_dead_band_and_bad_readings(
    ets: Robot, limits: Limits
) -> None:
    mode = ActiveMode(ets, limits, deadband=1.0)
    mode.reset(fake_state(0.0, REACH))
    for k in range(500):
        f = np.array([0.0, 0.9, 0.0]) if k % 2 else np.array([np.nan, 50.0, 0.0])
        ref = mode.update(k * DT, DT, fake_state(k * DT, REACH, f))
        np.testing.assert_array_equal(ref.q, mode.q)
    np.testing.assert_allclose(mode.q, REACH, atol=1e-5)
    assert not mode.qd.any()


def test_active_admittance_speed_and_discrete_consistency(ets: Robot, limits: Limits) -> None:
    """Steady handle speed = (|F| − dead band) / b, and q, q̇, q̈ agree step to step."""
    mass, damping, deadband = 2.0, 60.0, 1.0
    mode = ActiveMode(ets, limits, mass=mass, damping=damping, deadband=deadband)
    mode.reset(fake_state(0.0, REACH))
    F = np.array([0.0, 10.0, 0.0])
    prev = None
    for k in range(600):
        ref = mode.update(k * DT, DT, fake_state(k * DT, mode.q, F))
        if prev is not None:
            np.testing.assert_allclose(ref.q - prev.q, DT * ref.qd, atol=1e-12)
            np.testing.assert_allclose(ref.qd - prev.qd, DT * ref.qdd, atol=1e-12)
        prev = ref
    v = ets.jacobian(mode.q, "handle") @ mode.qd
    np.testing.assert_allclose(v, (10.0 - deadband) / damping * np.array([0, 1, 0]), atol=3e-3)


def test_active_stays_inside_a_tight_rom_and_the_limits(ets: Robot) -> None:
    """Pushing forward straightens the elbow, until the patient's ROM bound (J4 ≥ 30°)."""
    lim = Limits.for_patient(
        ets,
        lower=np.radians([-45, -30, -85, 30, -85, -30, -50]),
        velocity=math.radians(30.0),
        acceleration=math.radians(120.0),
    )
    mode = ActiveMode(ets, lim)
    mode.reset(fake_state(0.0, REACH))
    F = np.array([20.0, 0.0, 0.0])
    qs, qds, qdds = [], [], []
    for k in range(6000):
        ref = mode.update(k * DT, DT, fake_state(k * DT, mode.q, F))
        qs.append(ref.q)
        qds.append(ref.qd)
        qdds.append(ref.qdd)
    q, qd, qdd = np.array(qs), np.array(qds), np.array(qdds)
    assert np.all(q >= lim.lower) and np.all(q <= lim.upper)
    assert np.max(np.abs(qd)) <= lim.velocity[0] + 1e-12
    assert np.max(np.abs(qdd)) <= lim.acceleration[0] + 1e-9
    assert abs(q[-1, 3] - lim.lower[3]) < math.radians(1.0)  # pushed to the bound...
    assert np.max(np.abs(qd[-100:])) < 1e-3  # ...and held there, at rest


def test_active_reference_does_not_run_away_from_a_blocked_arm(ets: Robot, limits: Limits) -> None:
    mode = ActiveMode(ets, limits, max_lead=0.1)
    mode.reset(fake_state(0.0, REACH))
    for k in range(4000):  # the arm is stuck at REACH while the patient pushes
        mode.update(k * DT, DT, fake_state(k * DT, REACH, np.array([0.0, 15.0, 0.0])))
    assert np.max(np.abs(mode.q - REACH)) <= 0.1 + 1e-3


# ---------------------------------------------------------------------- assistive


@pytest.fixture(scope="module")
def elbow(ets: Robot) -> Trajectory:
    return make_exercise("elbow-flexion", ets)


def _flexed_target(ets: Robot, elbow: Trajectory) -> np.ndarray:
    return ets.fk(elbow.evaluate(5.0)[0], "handle")  # the handle at full flexion


def test_assistive_no_effort_no_assistance_holds(
    ets: Robot, model: Robot, elbow: Trajectory
) -> None:
    mode = AssistiveMode(elbow, ets, assistance=0.0)
    run = simulate(ets, model, mode, elbow.start, 2.0)
    assert mode.s == 0.0
    assert np.all(run.ref_q == elbow.start)
    assert np.max(np.linalg.norm(run.x - run.x[0], axis=1)) < 1e-3


def test_assistive_effort_along_the_path_progresses(
    ets: Robot, model: Robot, elbow: Trajectory
) -> None:
    mode = AssistiveMode(elbow, ets, assistance=0.0)
    target = _flexed_target(ets, elbow)
    run = simulate(ets, model, mode, elbow.start, 3.0, target=target, every=10)
    assert mode.s > 1.5  # [s of exercise] nominal would be 3
    assert mode.effort > 1.0
    moved = run.x[-1] - run.x[0]
    assert moved @ (target - run.x[0]) / np.linalg.norm(target - run.x[0]) > 0.1  # [m]
    assert np.all(np.diff(run.ref_q[:, 3]) >= 0.0)  # flexing, never rewinding
    assert np.max(np.abs(run.q - run.ref_q)) < 0.05


@pytest.mark.parametrize("assistance", [0.3, 0.7])
def test_assistive_without_effort_progresses_at_the_assistance_rate(
    ets: Robot, model: Robot, elbow: Trajectory, assistance: float
) -> None:
    mode = AssistiveMode(elbow, ets, assistance=assistance)
    run = simulate(ets, model, mode, elbow.start, 2.0, every=10)
    assert mode.s == pytest.approx(assistance * 2.0, rel=1e-9)
    # the arm was moved for them, to where the progress says
    expected = ets.fk(elbow.evaluate(mode.s)[0], "handle") - run.x[0]
    assert np.linalg.norm(expected) > 5e-3
    # (within the PD harness's tracking lag, a few mm at this speed)
    assert np.linalg.norm(run.x[-1] - run.x[0] - expected) < 3e-3


def test_assistive_full_assistance_keeps_nominal_timing_whatever_the_patient_does(
    ets: Robot, model: Robot, elbow: Trajectory
) -> None:
    against = ets.fk(elbow.start, "handle") - np.array([0.0, 0.0, 0.2])  # pulls back down
    for target in (None, _flexed_target(ets, elbow), against):
        mode = AssistiveMode(elbow, ets, assistance=1.0)
        run = simulate(ets, model, mode, elbow.start, 1.0, target=target, every=50)
        assert mode.s == pytest.approx(1.0, abs=1e-9)
        for t, q in zip(run.t[:-1], run.ref_q[:-1], strict=True):
            np.testing.assert_allclose(q, elbow.evaluate(t + DT)[0], atol=1e-9)


def test_assistive_more_effort_more_progress_and_blending(ets: Robot, elbow: Trajectory) -> None:
    """Fake states: a constant force along the initial path direction."""
    x0 = ets.fk(elbow.evaluate(0.0)[0], "handle")
    x1 = ets.fk(elbow.evaluate(0.5)[0], "handle")
    u = (x1 - x0) / np.linalg.norm(x1 - x0)

    def run(force: float, assistance: float, seconds: float = 1.0) -> AssistiveMode:
        mode = AssistiveMode(elbow, ets, assistance=assistance, nominal_force=10.0)
        mode.reset(fake_state(0.0, elbow.start))
        for k in range(round(seconds / DT)):
            mode.update(k * DT, DT, fake_state(k * DT, elbow.start, force * u))
        return mode

    def progress(force: float, assistance: float) -> float:
        return run(force, assistance).s

    p = [progress(f, 0.0) for f in (0.5, 4.0, 8.0, 11.0)]
    assert p[0] == 0.0  # inside the dead band
    assert 0.0 < p[1] < p[2] < p[3]
    # effort alone earns rate r_p = (f_t − 1 N) / 10 N (nominal pace at 11 N); the robot
    # adds a × (1 − r_p). A patient who pushes along the path's current direction:
    for f, a in ((6.0, 0.0), (11.0, 0.0), (6.0, 0.5), (3.5, 0.4), (1.0, 0.6)):
        mode = AssistiveMode(elbow, ets, assistance=a, nominal_force=10.0)
        mode.reset(fake_state(0.0, elbow.start))
        for k in range(2000):
            mode.update(k * DT, DT, fake_state(k * DT, elbow.start, f * mode.tangent))
        assert mode.effort == pytest.approx(f, rel=1e-6)  # the tangent turns slowly
        r_p = (f - 1.0) / 10.0
        assert mode.sd == pytest.approx(r_p + a * (1.0 - r_p), abs=1e-3), (f, a)
    # assistance fills in what's missing: a blend between effort alone and nominal
    for f in (0.0, 4.0):
        alone, half, full = progress(f, 0.0), progress(f, 0.5), progress(f, 1.0)
        assert alone < half < full
        assert full == pytest.approx(1.0, abs=1e-9)
    # pushing against the path never rewinds it
    mode = AssistiveMode(elbow, ets, assistance=0.0)
    mode.reset(fake_state(0.0, elbow.start))
    s_prev = 0.0
    for k in range(2000):
        push = 15.0 * u if k < 1000 else -15.0 * u
        mode.update(k * DT, DT, fake_state(k * DT, elbow.start, push))
        assert mode.s >= s_prev
        s_prev = mode.s


def test_assistive_reference_is_consistent(ets: Robot, elbow: Trajectory) -> None:
    """q̇d = θd'(s) ṡ and q̈d = θd'' ṡ² + θd' s̈ agree with the steps the reference takes."""
    mode = AssistiveMode(elbow, ets, assistance=0.2)
    mode.reset(fake_state(0.0, elbow.start))
    rng = np.random.default_rng(1)
    x0 = ets.fk(elbow.evaluate(0.0)[0], "handle")
    u = ets.fk(elbow.evaluate(1.0)[0], "handle") - x0
    u /= np.linalg.norm(u)
    refs = []
    for k in range(3000):
        f = (8.0 + 4.0 * math.sin(2 * math.pi * 0.7 * k * DT)) * u
        f = f + rng.normal(0.0, 0.2, 3)
        refs.append(mode.update(k * DT, DT, fake_state(k * DT, elbow.start, f)))
    q = np.array([r.q for r in refs])
    qd = np.array([r.qd for r in refs])
    qdd = np.array([r.qdd for r in refs])
    # semi-implicit steps: q_{k+1} − q_k ≈ dt q̇_{k+1}, to O(dt²) q̈
    bound = DT**2 * (1.0 + float(np.max(np.abs(qdd))))
    assert np.max(np.abs(np.diff(q, axis=0) - DT * qd[1:])) < bound
    assert np.max(np.abs(np.diff(qd, axis=0) - DT * qdd[1:])) < 10 * bound
    assert mode.s > 0.5


def test_assistance_level_is_checked(ets: Robot, elbow: Trajectory) -> None:
    for bad in (-0.1, 1.1, math.nan):
        with pytest.raises(InvalidGain, match="assistance"):
            AssistiveMode(elbow, ets, assistance=bad)
    mode = AssistiveMode(elbow, ets, assistance=0.5)
    mode.assistance = 0.8
    assert mode.assistance == 0.8
    with pytest.raises(InvalidGain):
        mode.assistance = 2.0


def test_tabulated_passive_mode_equals_evaluation() -> None:
    robot = load_robot("ets-marse")
    traj = make_exercise("diagonal-reaching", robot)
    state = JointState(0.0, np.zeros(7), np.zeros(7), np.zeros(7))
    exact, table = PassiveMode(traj), PassiveMode(traj, dt=1e-3)
    exact.reset(state)
    table.reset(state)
    for t in np.concatenate([np.arange(0.0, traj.duration + 0.5, 0.137), [0.0005, 3.0001]]):
        t = round(float(t), 4)
        a, b = exact.update(t, 1e-3, state), table.update(t, 1e-3, state)
        assert np.array_equal(a.q, b.q) or np.allclose(a.q, b.q, atol=1e-12)
        assert np.allclose(a.qd, b.qd, atol=1e-12) and np.allclose(a.qdd, b.qdd, atol=1e-12)
    table.update(traj.duration + 0.1, 1e-3, state)
    assert table.done
