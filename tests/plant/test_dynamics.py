"""Properties of the rigid-body models: D(q), C, G, N, forward/inverse dynamics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import Robot, TwoLinkClosedForm, load_robot
from plant.params import DEFAULT_TWO_LINK

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


def _q(robot: Robot, seed: int, vel: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.lower, robot.upper), rng.uniform(-vel, vel, robot.n)


@pytest.mark.parametrize("name", ["ets", "ets_patient", "consistent"])
@settings(max_examples=60, deadline=None)
@given(seed=SEEDS)
def test_mass_matrix_is_symmetric_positive_definite(name, seed, request) -> None:
    robot: Robot = request.getfixturevalue(name)
    q, _ = _q(robot, seed)
    d = robot.mass_matrix(q)
    assert np.allclose(d, d.T, atol=1e-12)
    assert np.linalg.eigvalsh(d).min() > 1e-6


def test_printed_arm_mass_matrix_is_indefinite_at_theta2_zero(printed) -> None:
    """The eq-48 erratum: D11's cos θ2 coefficient 1.6 (should be 2h = 2.4)."""
    d = printed.mass_matrix(np.array([0.3, 0.0]))
    assert np.linalg.det(d) < 0.0
    assert np.linalg.eigvalsh(d).min() < 0.0
    # ... but positive definite on the seed's own trajectory band θ2 ∈ [1.25, 2.0]
    for t2 in np.linspace(1.25, 2.0, 16):
        assert np.linalg.eigvalsh(printed.mass_matrix(np.array([0.0, t2]))).min() > 0.0


def _skew_residual(robot: Robot, q: np.ndarray, qd: np.ndarray, h: float = 1e-6) -> float:
    d_dot = (robot.mass_matrix(q + h * qd) - robot.mass_matrix(q - h * qd)) / (2 * h)
    n = d_dot - 2.0 * robot.coriolis_matrix(q, qd)
    return float(np.abs(n + n.T).max() / max(1.0, np.abs(d_dot).max()))


@pytest.mark.parametrize("name", ["ets", "ets_patient", "consistent"])
@settings(max_examples=40, deadline=None)
@given(seed=SEEDS)
def test_d_dot_minus_2c_is_skew_symmetric(name, seed, request) -> None:
    robot: Robot = request.getfixturevalue(name)
    q, qd = _q(robot, seed)
    assert _skew_residual(robot, q, qd) < 1e-7


def test_consistent_closed_form_is_skew_but_printed_is_not(printed) -> None:
    cf = load_robot("two-link-seed-consistent")
    cf.dynamics = TwoLinkClosedForm(DEFAULT_TWO_LINK, printed=False)
    rng = np.random.default_rng(1)
    worst_printed = 0.0
    for _ in range(20):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-2, 2, 2)
        assert _skew_residual(cf, q, qd) < 1e-7
        worst_printed = max(worst_printed, _skew_residual(printed, q, qd))
    assert worst_printed > 1e-2


@settings(max_examples=100, deadline=None)
@given(seed=SEEDS)
def test_consistent_closed_form_equals_urdf_pinocchio(seed, consistent) -> None:
    cf = TwoLinkClosedForm(DEFAULT_TWO_LINK, printed=False)
    rng = np.random.default_rng(seed)
    q, qd, tau = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2), rng.uniform(-50, 50, 2)
    assert np.abs(cf.mass_matrix(q) - consistent.mass_matrix(q)).max() < 1e-9
    assert np.abs(cf.coriolis(q, qd) - consistent.coriolis(q, qd)).max() < 1e-9
    assert np.abs(cf.coriolis_matrix(q, qd) - consistent.coriolis_matrix(q, qd)).max() < 1e-9
    assert np.abs(cf.gravity(q) - consistent.gravity(q)).max() < 1e-9
    assert np.abs(cf.aba(q, qd, tau) - consistent.forward_dynamics(q, qd, tau)).max() < 1e-9


def test_printed_arm_is_eq_48_literally(printed) -> None:
    q, qd = np.array([0.4, 1.3]), np.array([0.7, -1.1])
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    d = np.array([[2.96 + 1.6 * c2, 0.96 + 1.2 * c2], [0.96 + 1.2 * c2, 0.96]])
    c = np.array([-1.2 * s2 * qd[1] ** 2 - 2.4 * s2 * qd[0] * qd[1], 1.2 * s2 * qd[1] ** 2])
    g = np.array(
        [11.772 * np.cos(q[0] + q[1]) + 19.62 * np.cos(q[0]), 11.772 * np.cos(q[0] + q[1])]
    )
    assert np.allclose(printed.mass_matrix(q), d, atol=1e-12)
    assert np.allclose(printed.coriolis(q, qd), c, atol=1e-12)
    assert np.allclose(printed.gravity(q), g, atol=1e-12)
    assert np.allclose(printed.nonlinear(q, qd), -c - g, atol=1e-12)


@pytest.mark.parametrize("name", ["ets", "ets_patient", "consistent"])
@settings(max_examples=40, deadline=None)
@given(seed=SEEDS)
def test_gravity_is_gradient_of_potential_energy(name, seed, request) -> None:
    robot: Robot = request.getfixturevalue(name)
    q, _ = _q(robot, seed)
    h = 1e-6
    grad = np.array(
        [
            (robot.potential_energy(q + h * e) - robot.potential_energy(q - h * e)) / (2 * h)
            for e in np.eye(robot.n)
        ]
    )
    assert np.abs(grad - robot.gravity(q)).max() < 1e-6


@pytest.mark.parametrize("name", ["ets", "ets_patient", "consistent", "printed"])
@settings(max_examples=40, deadline=None)
@given(seed=SEEDS)
def test_forward_and_inverse_dynamics_are_inverse(name, seed, request) -> None:
    robot: Robot = request.getfixturevalue(name)
    q, qd = _q(robot, seed)
    if name == "printed":
        q[1] = np.clip(q[1], 1.25, 2.0)  # D is only definite there
    qdd = np.random.default_rng(seed).uniform(-5, 5, robot.n)
    tau = robot.inverse_dynamics(q, qd, qdd)
    assert np.allclose(robot.forward_dynamics(q, qd, tau), qdd, atol=1e-8)
    # eq 3: q̈ = D⁻¹ (N + τ)
    rhs = robot.nonlinear(q, qd) + tau
    assert np.allclose(np.linalg.solve(robot.mass_matrix(q), rhs), qdd, atol=1e-8)
    # N = −C q̇ − G − F
    n_expected = -robot.coriolis(q, qd) - robot.gravity(q) - robot.friction(qd)
    assert np.allclose(robot.nonlinear(q, qd), n_expected, atol=1e-10)


def test_friction_is_viscous_plus_smooth_coulomb(ets) -> None:
    qd = np.linspace(-1.0, 1.0, 7)
    f = ets.friction(qd)
    assert np.allclose(f, ets.viscous * qd + ets.coulomb * np.tanh(qd / ets.coulomb_v0))
    assert np.all(f * qd >= 0.0)  # always dissipative
    assert np.allclose(ets.friction(np.zeros(7)), 0.0)


def test_robot_only_mass_is_seed_total(ets) -> None:
    assert ets.total_mass() == pytest.approx(10.542, abs=1e-9)


def test_patient_arm_adds_winter_segment_masses(ets, ets_patient) -> None:
    # Winter: (0.028 + 0.016 + 0.006) × 75 kg = 3.75 kg
    assert ets_patient.total_mass() - ets.total_mass() == pytest.approx(3.75, abs=1e-9)
    q = np.radians([0, 90, 0, 0, 0, 0, 0])  # arm stretched forward
    g_robot, g_true = ets.gravity(q)[1], ets_patient.gravity(q)[1]
    assert g_true > g_robot > 0
    # plant.md: J2's gravity load with the arm horizontal is "about 35 N·m"
    assert 25.0 < g_true < 45.0
