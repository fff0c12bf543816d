"""Trajectories, the exercise library, reference validation and the approach segment.

Properties, not examples: analytic derivatives against finite differences for every
exercise, boundary conditions, C² continuity, speed scaling, the square's geometry,
and validation naming the joint, limit and time of crafted violations.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.references import (
    Limits,
    ReferenceRejected,
    approach,
    check_reference,
    patient_model,
    validate_reference,
)
from control.trajectories import (
    EXERCISES,
    MAX_EXERCISE_SPEED_DEG_S,
    CartesianSquare,
    CubicSpline,
    Hold,
    Piecewise,
    Quintic,
    Repeated,
    Stroke,
    TimeScaled,
    Trajectory,
    TrajectoryError,
    UnknownExercise,
    cartesian_square,
    make_exercise,
    min_jerk,
    oscillation,
    seed_steps,
)
from plant import PatientProfile, Robot, load_robot

PATIENT = PatientProfile(height_m=1.75, mass_kg=75.0)
SEVEN = [k for k, s in EXERCISES.items() if s.dof == 7]


@pytest.fixture(scope="module")
def ets() -> Robot:
    return load_robot("ets-marse")


@pytest.fixture(scope="module")
def two_link() -> Robot:
    return load_robot("two-link-seed-printed")


@pytest.fixture(scope="module")
def square(ets: Robot) -> CartesianSquare:
    return cartesian_square(ets)


def _robot_for(exercise_id: str, ets: Robot, two_link: Robot) -> Robot:
    return ets if EXERCISES[exercise_id].dof == 7 else two_link


def _fd_check(traj: Trajectory, ts: np.ndarray, h: float = 1e-5) -> tuple[float, float]:
    """Largest |q̇ − FD(q)| and |q̈ − FD(q̇)| at the times ``ts`` (central differences)."""
    q_p, qd_p, _ = traj.evaluate(ts + h)
    q_m, qd_m, _ = traj.evaluate(ts - h)
    _, qd, qdd = traj.evaluate(ts)
    return (
        float(np.max(np.abs((q_p - q_m) / (2 * h) - qd))),
        float(np.max(np.abs((qd_p - qd_m) / (2 * h) - qdd))),
    )


# --------------------------------------------------------------- derivatives


# every exercise at nominal speed, and (closed cycles only) faster and repeated
FD_CASES = [(k, 1.0, 1) for k in EXERCISES] + [(k, 1.7, 2) for k in SEVEN]


@pytest.mark.parametrize(("exercise_id", "speed", "reps"), FD_CASES)
def test_exercise_derivatives_match_finite_differences(
    exercise_id: str, speed: float, reps: int, ets: Robot, two_link: Robot
) -> None:
    robot = _robot_for(exercise_id, ets, two_link)
    traj = make_exercise(exercise_id, robot, speed=speed, repetitions=reps)
    rng = np.random.default_rng(7)
    ts = rng.uniform(1e-3, traj.duration - 1e-3, 400)
    err_v, err_a = _fd_check(traj, ts)
    scale_v = 1.0 + float(np.max(np.abs(traj.evaluate(ts)[1])))
    scale_a = 1.0 + float(np.max(np.abs(traj.evaluate(ts)[2])))
    assert err_v < 1e-6 * scale_v, (exercise_id, err_v)
    assert err_a < 1e-5 * scale_a, (exercise_id, err_a)


@pytest.mark.parametrize("exercise_id", list(EXERCISES))
def test_scalar_sample_equals_grid(exercise_id: str, ets: Robot, two_link: Robot) -> None:
    traj = make_exercise(exercise_id, _robot_for(exercise_id, ets, two_link))
    ts = np.linspace(-0.5, traj.duration + 0.5, 37)
    q, qd, qdd = traj.evaluate(ts)
    for k, t in enumerate(ts):
        ref = traj.sample(float(t))
        np.testing.assert_allclose(ref.q, q[k], atol=1e-12)
        np.testing.assert_allclose(ref.qd, qd[k], atol=1e-12)
        np.testing.assert_allclose(ref.qdd, qdd[k], atol=1e-12)


def test_trajectories_hold_at_rest_outside_their_interval(ets: Robot) -> None:
    traj = make_exercise("drinking", ets)
    for t in (-1.0, traj.duration + 1.0):
        q, qd, qdd = traj.evaluate(t)
        end = traj.start if t < 0 else traj.end
        np.testing.assert_allclose(q, end, atol=1e-12)
        assert not qd.any() and not qdd.any()


# --------------------------------------------------------------- building blocks

finite = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(finite, min_size=12, max_size=12),
    st.floats(0.2, 20.0),
)
def test_quintic_meets_all_six_boundary_conditions(vals: list[float], T: float) -> None:
    q0, q1, v0, v1, a0, a1 = (np.array(vals[2 * i : 2 * i + 2]) for i in range(6))
    traj = Quintic(q0, q1, T, v0=v0, v1=v1, a0=a0, a1=a1)
    for t, (q, v, a) in ((0.0, (q0, v0, a0)), (T, (q1, v1, a1))):
        got = traj._eval(np.array([t]))
        for x, want in zip(got, (q, v, a), strict=True):
            np.testing.assert_allclose(x[0], want, atol=1e-9 * (1 + 1 / T**2))


@settings(max_examples=40, deadline=None)
@given(st.lists(finite, min_size=4, max_size=4), st.floats(0.5, 20.0))
def test_min_jerk_rest_to_rest(vals: list[float], T: float) -> None:
    q0, q1 = np.array(vals[:2]), np.array(vals[2:])
    traj = min_jerk(q0, q1, T)
    q, qd, qdd = traj.evaluate(np.array([0.0, T / 2, T]))
    np.testing.assert_allclose(q[0], q0, atol=1e-12)
    np.testing.assert_allclose(q[2], q1, atol=1e-12)
    np.testing.assert_allclose(qd[[0, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd[[0, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(q[1], 0.5 * (q0 + q1), atol=1e-12)  # symmetric
    np.testing.assert_allclose(qd[1], 1.875 * (q1 - q0) / T, atol=1e-12)  # peak speed
    # the jerk of a min-jerk move is the quintic's: 60 Δ/T³ at both ends
    h = 1e-6
    jerk0 = (traj.evaluate(h)[2] - traj.evaluate(0.0)[2]) / h
    np.testing.assert_allclose(jerk0, 60 * (q1 - q0) / T**3, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("ramp", [0.1, 0.25, 0.5])
def test_cruise_stroke_is_rest_to_rest_with_its_peak_speed(ramp: float) -> None:
    q0, q1, T = np.array([0.3, -1.0]), np.array([1.5, 0.2]), 4.0
    traj = Stroke(q0, q1, T, "cruise", ramp)
    ts = np.linspace(0.0, T, 40001)
    q, qd, qdd = traj.evaluate(ts)
    np.testing.assert_allclose(q[[0, -1]], [q0, q1], atol=1e-12)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.max(np.abs(qd), axis=0), np.abs(q1 - q0) / ((1 - ramp) * T))
    assert np.all(np.diff(q[:, 0]) >= 0.0)  # monotone
    # acceleration is continuous (C²): no jump larger than one step's worth of jerk
    jerk = 1.875 * 2 * np.max(np.abs(q1 - q0)) / ((1 - ramp) * (ramp * T) ** 2)
    assert np.max(np.abs(np.diff(qdd, axis=0))) < jerk * (ts[1] - ts[0])


def test_cyclic_strokes_are_closed_and_c2() -> None:
    traj = oscillation([0.1, 0.2], [0.5, -0.3], 8.0)
    assert traj.is_closed(1e-12)
    for t in traj.starts[1:]:
        lo = traj.evaluate(t - 1e-9)
        hi = traj.evaluate(t + 1e-9)
        for a, b in zip(lo, hi, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-6)
    with pytest.raises(TrajectoryError, match="starts"):
        Piecewise([Hold([0.0], 1.0), Hold([0.1], 1.0)])


@settings(max_examples=25, deadline=None)
@given(
    st.integers(3, 12),
    st.integers(0, 2**31 - 1),
    st.sampled_from(["clamped", "natural"]),
)
def test_spline_is_c2_and_matches_scipy(k: int, seed: int, bc: str) -> None:
    from scipy.interpolate import CubicSpline as SciPySpline

    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.2, 2.0, k))
    pts = rng.uniform(-1.0, 1.0, (k, 3))
    v0, v1 = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    sp = CubicSpline(times, pts, bc=bc, v0=v0, v1=v1)  # type: ignore[arg-type]
    ref = SciPySpline(times - times[0], pts, bc_type=((1, v0), (1, v1)) if bc == "clamped" else bc)
    ts = np.linspace(0.0, sp.duration, 997)
    q, qd, qdd = sp.evaluate(ts)
    np.testing.assert_allclose(q, ref(ts), atol=1e-9)
    np.testing.assert_allclose(qd, ref(ts, 1), atol=1e-8)
    np.testing.assert_allclose(qdd, ref(ts, 2), atol=1e-7)
    # interpolates, and q, q̇, q̈ are continuous at every interior knot
    np.testing.assert_allclose(sp.evaluate(sp.knots)[0], pts, atol=1e-12)
    d = 1e-9
    jerk = float(np.max(np.abs(np.diff(sp.M, axis=0)) / np.diff(sp.knots)[:, None]))
    vmax, amax = float(np.max(np.abs(qd))), float(np.max(np.abs(qdd)))
    for t in sp.knots[1:-1]:  # a jump would be O(1); a continuous function moves O(d)
        lo, hi = sp.evaluate(t - d), sp.evaluate(t + d)
        assert np.max(np.abs(lo[0] - hi[0])) < 4 * d * vmax + 1e-12
        assert np.max(np.abs(lo[1] - hi[1])) < 4 * d * amax + 1e-12
        assert np.max(np.abs(lo[2] - hi[2])) < 4 * d * jerk + 1e-12
    if bc == "clamped":
        np.testing.assert_allclose(
            sp.evaluate(np.array([0.0, sp.duration]))[1], [v0, v1], atol=1e-10
        )
    else:
        np.testing.assert_allclose(sp.evaluate(np.array([0.0, sp.duration]))[2], 0.0, atol=1e-10)


def test_spline_rejects_bad_waypoints() -> None:
    with pytest.raises(TrajectoryError, match="increase"):
        CubicSpline([0.0, 1.0, 1.0], [[0.0], [1.0], [2.0]])
    with pytest.raises(TrajectoryError, match="waypoints"):
        CubicSpline([0.0], [[0.0]])


@pytest.mark.parametrize("speed", [0.5, 1.3, 2.0])
def test_speed_scaling_scales_derivatives(speed: float, ets: Robot) -> None:
    base = make_exercise("diagonal-reaching", ets)
    fast = make_exercise("diagonal-reaching", ets, speed=speed)
    assert fast.duration == pytest.approx(base.duration / speed)
    ts = np.linspace(0.0, fast.duration, 301)
    q, qd, qdd = fast.evaluate(ts)
    q0, qd0, qdd0 = base.evaluate(ts * speed)
    np.testing.assert_allclose(q, q0, atol=1e-12)
    np.testing.assert_allclose(qd, speed * qd0, atol=1e-12)
    np.testing.assert_allclose(qdd, speed**2 * qdd0, atol=1e-12)
    np.testing.assert_allclose(fast.peak_speed(), speed * base.peak_speed(), rtol=1e-3)


def test_repetitions_repeat_the_cycle(ets: Robot) -> None:
    one = make_exercise("shoulder-rotation", ets)
    three = make_exercise("shoulder-rotation", ets, repetitions=3)
    assert isinstance(three, Repeated)
    assert three.duration == pytest.approx(3 * one.duration)
    ts = np.linspace(0.0, one.duration, 101)
    for k in range(3):
        for a, b in zip(three.evaluate(ts + k * one.duration), one.evaluate(ts), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-12)
    # C² across the repetition boundary
    for a, b in zip(
        three.evaluate(one.duration - 1e-9), three.evaluate(one.duration + 1e-9), strict=True
    ):
        np.testing.assert_allclose(a, b, atol=1e-6)
    with pytest.raises(TrajectoryError, match="closed cycle"):
        Repeated(seed_steps(), 2)
    with pytest.raises(TrajectoryError, match="repetitions"):
        make_exercise("shoulder-rotation", ets, repetitions=0)


def test_time_scaled_rejects_bad_speed(ets: Robot) -> None:
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(TrajectoryError, match="speed"):
            TimeScaled(make_exercise("elbow-flexion", ets), bad)


# --------------------------------------------------------------- the library


def test_seed_steps_follow_eqs_51_52(two_link: Robot) -> None:
    traj = make_exercise("seed-2dof-steps", two_link)
    assert traj.duration == 5.0 and traj.n == 2
    t = np.linspace(0.0, 6.0, 61)
    q, qd, qdd = traj.evaluate(t)
    e4, e1 = np.exp(-4 * t), np.exp(-t)
    np.testing.assert_allclose(q[:, 0], 0.35 * e4 - 1.4 * e1 + 1.25, atol=1e-14)
    np.testing.assert_allclose(q[:, 1], -0.25 * e4 + e1 + 1.25, atol=1e-14)
    np.testing.assert_allclose(qd[:, 0], -1.4 * e4 + 1.4 * e1, atol=1e-14)
    np.testing.assert_allclose(qdd[:, 1], -4.0 * e4 + e1, atol=1e-14)


# joint (0-based) → (min, max) [deg] that plant.md's library table names
NAMED_RANGES = {
    "elbow-flexion": {3: (10, 100)},
    "shoulder-flexion": {1: (0, 90)},
    "shoulder-rotation": {2: (-40, 40)},
    "forearm-pronation": {4: (-60, 60)},
    "wrist-flexion": {6: (-40, 40)},
    "diagonal-reaching": {0: (0, 60), 1: (0, 75), 3: (10, 90)},
    "drinking": {1: (30, 30), 3: (20, 120), 4: (45, 45)},
}


@pytest.mark.parametrize("exercise_id", list(NAMED_RANGES))
def test_library_moves_the_joints_plant_md_names(exercise_id: str, ets: Robot) -> None:
    traj = make_exercise(exercise_id, ets)
    q = np.degrees(traj.evaluate(traj.grid(0.001))[0])
    for j, (lo, hi) in NAMED_RANGES[exercise_id].items():
        assert q[:, j].min() == pytest.approx(lo, abs=1e-6), (exercise_id, j)
        assert q[:, j].max() == pytest.approx(hi, abs=1e-6), (exercise_id, j)
    moving = set(np.flatnonzero(np.ptp(q, axis=0) > 1e-9).tolist())
    named_moving = {j for j, (lo, hi) in NAMED_RANGES[exercise_id].items() if hi > lo}
    assert moving == named_moving
    assert traj.is_closed(1e-12)
    assert traj.duration == EXERCISES[exercise_id].default_duration


@pytest.mark.parametrize("exercise_id", list(EXERCISES))
def test_library_within_speed_cap_and_patient_limits(
    exercise_id: str, ets: Robot, two_link: Robot
) -> None:
    robot = _robot_for(exercise_id, ets, two_link)
    traj = make_exercise(exercise_id, robot)
    if robot.n == 7:
        peak = np.degrees(traj.peak_speed(dt=0.001))
        assert peak.max() <= MAX_EXERCISE_SPEED_DEG_S + 1e-9
    report = validate_reference(traj, Limits.for_patient(robot), patient_model(robot, PATIENT))
    assert report.ok, str(report)


def test_registry_errors(ets: Robot, two_link: Robot) -> None:
    with pytest.raises(UnknownExercise) as info:
        make_exercise("juggling", ets)
    for k in EXERCISES:
        assert k in str(info.value)
    with pytest.raises(TrajectoryError, match="2-DoF"):
        make_exercise("seed-2dof-steps", ets)
    with pytest.raises(TrajectoryError, match="7-DoF"):
        make_exercise("elbow-flexion", two_link)
    spec = EXERCISES["cartesian-square"]
    assert spec.name and spec.description and spec.default_duration == 16.0


def test_cartesian_square_traces_the_square(ets: Robot, square: CartesianSquare) -> None:
    ts = np.linspace(0.0, square.duration, 16001)  # 1 ms: between the 25 ms knots too
    q, qd, _ = square.evaluate(ts)
    x = np.array([ets.fk(qk, "handle") for qk in q])
    target = square.handle_target(ts)
    assert np.max(np.linalg.norm(x - target, axis=1)) < 1e-4
    # the target itself: a 0.15 m square in the frontal (Y–Z) plane, one side per 4 s
    c = square.corners
    assert np.ptp(target[:, 0]) < 1e-12  # constant X: frontal plane
    sides = np.linalg.norm(np.diff(c, axis=0), axis=1)
    np.testing.assert_allclose(sides, 0.15, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.diff(c, axis=0)) @ np.ones(3), 0.15, atol=1e-12)
    for k in range(5):
        np.testing.assert_allclose(square.handle_target(4.0 * k), c[k], atol=1e-12)
    # straight sides: the target stays on the segment between consecutive corners
    k = np.minimum((ts // 4.0).astype(int), 3)
    a, b = c[k], c[k + 1]
    u = (b - a) / 0.15
    off = (target - a) - ((target - a) * u).sum(axis=1, keepdims=True) * u
    assert np.max(np.linalg.norm(off, axis=1)) < 1e-12
    # inside the limits, under the speed cap, rest at both ends
    assert np.all(q >= ets.lower) and np.all(q <= ets.upper)
    assert np.degrees(np.max(np.abs(qd))) <= MAX_EXERCISE_SPEED_DEG_S
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-12)


def test_cartesian_square_repeats(ets: Robot) -> None:
    traj = make_exercise("cartesian-square", ets, repetitions=2)
    assert traj.duration == pytest.approx(32.0)


# --------------------------------------------------------------- validation

V_LIM = math.radians(90.0)


def _assert_first_time(
    t_named: float, f: Callable[[np.ndarray], np.ndarray], bound: float, dt: float
) -> None:
    """``t_named`` is the first sample of the validation grid past the crossing:
    ``f > bound`` there, and ``f ≤ bound`` everywhere up to one grid step before."""
    assert f(np.array([t_named]))[0] > bound
    before = np.linspace(0.0, t_named - dt, max(int((t_named - dt) / (dt / 20)), 2))
    assert np.all(f(before) <= bound)


def test_validation_names_joint_velocity_and_time(ets: Robot) -> None:
    # J4 from 10° to 110° in 1.5 s: min-jerk peak 1.875·100°/1.5 = 125°/s > 90°/s
    q0 = np.radians([0, 0, 0, 10, 0, 0, 0])
    q1 = np.radians([0, 0, 0, 110, 0, 0, 0])
    traj = Piecewise([Hold(q0, 2.0), min_jerk(q0, q1, 1.5)])
    report = validate_reference(traj, Limits.from_robot(ets), dt=0.001)
    assert not report.ok
    (v,) = report.violations
    assert (v.joint, v.limit) == (4, "velocity")
    # analytic crossing: 30 τ²(1−τ)² Δ/T = v_lim
    tau = np.linspace(0, 0.5, 200001)
    speed = 30 * tau**2 * (1 - tau) ** 2 * math.radians(100) / 1.5
    t_star = 2.0 + 1.5 * tau[np.argmax(speed > V_LIM)]
    assert t_star - 1e-5 <= v.t < t_star + 0.001
    _assert_first_time(v.t, lambda t: np.abs(traj.evaluate(t)[1][:, 3]), V_LIM, 0.001)
    assert v.bound == pytest.approx(V_LIM)
    assert re.fullmatch(
        rf"J4 velocity \d\.\d+ rad/s exceeds 1\.57 rad/s at t = {v.t:.2f} s", str(v)
    ), str(v)
    with pytest.raises(ReferenceRejected) as info:
        check_reference(traj, Limits.from_robot(ets), dt=0.001)
    assert info.value.violations == report.violations
    assert "J4 velocity" in str(info.value)


def test_validation_names_position_and_acceleration(ets: Robot) -> None:
    lim = Limits.for_patient(
        ets, upper=np.radians([120, 80, 75, 120, 85, 20, 60]), acceleration=2.0
    )
    q0 = np.radians([0, 0, 0, 90, 0, 0, 0])
    q1 = np.radians([0, 85, 0, 90, 0, 0, 0])
    traj = min_jerk(q0, q1, 6.0)
    report = validate_reference(traj, lim, dt=0.002)
    kinds = {(v.joint, v.limit) for v in report.violations}
    assert kinds == {(2, "upper position")}
    (v,) = report.violations
    _assert_first_time(v.t, lambda t: traj.evaluate(t)[0][:, 1], math.radians(80), 0.002)
    assert "below" not in str(v) and "upper limit" in str(v)
    # faster: the acceleration (peak 5.77 Δ/T²) also breaks the 2 rad/s² limit, first
    fast = min_jerk(q0, q1, 2.0)
    report = validate_reference(fast, lim, dt=0.001)
    assert [(v.joint, v.limit) for v in report.violations] == [
        (2, "acceleration"),
        (2, "upper position"),
    ]
    a = report.violations[0]
    _assert_first_time(a.t, lambda t: np.abs(fast.evaluate(t)[2][:, 1]), 2.0, 0.001)
    # below the lower limit
    low = min_jerk(q0, np.radians([0, -40, 0, 90, 0, 0, 0]), 6.0)
    (v,) = validate_reference(low, Limits.from_robot(ets)).violations
    assert (v.joint, v.limit) == (2, "lower position") and "below the lower limit" in str(v)


def test_validation_predicts_torque_with_the_patient_arm(ets: Robot) -> None:
    model = patient_model(ets, PATIENT)
    traj = make_exercise("shoulder-flexion", ets)
    lim = Limits.for_patient(ets)
    assert validate_reference(traj, lim, model).ok
    # a weaker J2 actuator (30 N·m) cannot hold the patient's arm near 90°...
    weak = Limits(
        lim.lower, lim.upper, lim.velocity, lim.acceleration, lim.effort * [1, 0.75, 1, 1, 1, 1, 1]
    )
    report = validate_reference(traj, weak, model, dt=0.002)
    assert [(v.joint, v.limit) for v in report.violations] == [(2, "torque")]

    def tau2(t: np.ndarray) -> np.ndarray:
        q, qd, qdd = traj.evaluate(t)
        return np.array(
            [abs(model.inverse_dynamics(a, b, c)[1]) for a, b, c in zip(q, qd, qdd, strict=True)]
        )

    _assert_first_time(report.violations[0].t, tau2, 30.0, 0.002)
    assert "J2 torque" in str(report.violations[0]) and "N·m" in str(report.violations[0])
    # ...but the robot alone could: the check must include the patient
    assert validate_reference(traj, weak, ets).ok


def test_validation_flags_non_finite_references(ets: Robot) -> None:
    pts = np.tile(np.radians([0, 0, 0, 90, 0, 0, 0]), (3, 1))
    pts[1, 2] = np.nan
    with pytest.raises(TrajectoryError, match="finite"):
        CubicSpline([0, 1, 2], pts)

    class Broken(Hold):
        def _eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            q, qd, qdd = super()._eval(t)
            q[t > 0.5, 5] = np.nan
            return q, qd, qdd

    (v,) = validate_reference(Broken(pts[0], 1.0), Limits.from_robot(ets)).violations
    assert (v.joint, v.limit) == (6, "finite") and v.t == pytest.approx(0.505)
    assert str(v) == "J6 reference is not finite at t = 0.51 s"


def test_patient_limits_never_looser_than_the_device(ets: Robot) -> None:
    dev = Limits.from_robot(ets)
    wide = Limits.for_patient(ets, lower=-10.0, upper=10.0, velocity=100.0)
    np.testing.assert_array_equal(wide.lower, dev.lower)
    np.testing.assert_array_equal(wide.upper, dev.upper)
    np.testing.assert_array_equal(wide.velocity, dev.velocity)
    with pytest.raises(TrajectoryError, match="J3 lower limit"):
        Limits.for_patient(ets, lower=np.radians([0, 0, 80, 0, 0, 0, 0]))


# --------------------------------------------------------------- approach


@pytest.mark.parametrize("exercise_id", ["drinking", "cartesian-square", "seed-2dof-steps"])
def test_approach_starts_at_the_measured_pose_and_joins_c2(
    exercise_id: str, ets: Robot, two_link: Robot
) -> None:
    robot = _robot_for(exercise_id, ets, two_link)
    exercise = make_exercise(exercise_id, robot)
    rng = np.random.default_rng(3)
    q_meas = rng.uniform(0.2 * robot.lower, 0.5 * robot.upper)  # inside: lower ≤ 0 ≤ upper
    cap = math.radians(20.0)
    ref = approach(exercise, q_meas, peak_speed=cap)
    q, qd, qdd = ref.evaluate(0.0)
    np.testing.assert_allclose(q, q_meas, atol=1e-12)
    np.testing.assert_allclose(qd, 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd, 0.0, atol=1e-12)
    Ta = ref.approach_duration
    assert Ta >= 1.875 * np.max(np.abs(exercise.start - q_meas)) / cap - 1e-9
    # continuous q, q̇, q̈ at the junction (the exercise may start accelerating)
    lo, hi = ref.evaluate(Ta - 1e-9), ref.evaluate(Ta + 1e-9)
    for a, b in zip(lo, hi, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-6)
    for a, b in zip(ref.evaluate(Ta), exercise.evaluate(0.0), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
    # the approach obeys its speed cap; afterwards the reference *is* the exercise
    assert np.max(ref.move.peak_speed(dt=0.001)) <= cap * (1 + 1e-6)
    ts = np.linspace(0.0, exercise.duration, 97)
    for a, b in zip(ref.evaluate(ts + Ta), exercise.evaluate(ts), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    err_v, err_a = _fd_check(ref, np.linspace(1e-3, ref.duration - 1e-3, 300))
    assert err_v < 1e-5 and err_a < 1e-4
    assert ref.duration == pytest.approx(Ta + exercise.duration)


def test_approach_from_a_moving_arm_matches_its_velocity(ets: Robot) -> None:
    exercise = make_exercise("elbow-flexion", ets)
    qd_meas = np.radians([0, 5, 0, -10, 0, 0, 0])
    ref = approach(exercise, np.radians([0, 20, 0, 60, 0, 0, 0]), qd_measured=qd_meas)
    np.testing.assert_allclose(ref.evaluate(0.0)[1], qd_meas, atol=1e-12)
    assert validate_reference(ref, Limits.for_patient(ets), patient_model(ets, PATIENT)).ok


def test_approach_rejects_bad_input(ets: Robot) -> None:
    exercise = make_exercise("elbow-flexion", ets)
    with pytest.raises(TrajectoryError, match="measured pose"):
        approach(exercise, np.zeros(6))
    with pytest.raises(TrajectoryError, match="measured pose"):
        approach(exercise, np.full(7, np.nan))
    with pytest.raises(TrajectoryError, match="peak_speed"):
        approach(exercise, np.zeros(7), peak_speed=0.0)
