"""The participation metric (``control.participation``): who did the movement's positive
work. Its mathematics on given powers, then on the arm's own kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.participation import MIN_WORK_J, ParticipationAccumulator, powers
from plant import load_robot

DT = 1e-3
finite = st.floats(-50.0, 50.0, allow_nan=False)


def _run(pairs, dt: float = DT) -> ParticipationAccumulator:
    acc = ParticipationAccumulator()
    for p_patient, p_robot in pairs:
        acc.add(dt, p_patient, p_robot)
    return acc


def test_the_patient_doing_all_the_work_is_100_percent() -> None:
    acc = _run([(5.0, 0.0)] * 1000 + [(2.0, -3.0)] * 500)  # the robot only brakes
    assert acc.participation == pytest.approx(1.0)
    assert acc.work_patient == pytest.approx(6.0) and acc.work_robot == 0.0


def test_the_robot_doing_all_the_work_is_0_percent() -> None:
    acc = _run([(0.0, 4.0)] * 1000 + [(-1.0, 4.0)] * 1000)  # the patient only resists
    assert acc.participation == pytest.approx(0.0)


def test_shared_work_is_shared() -> None:
    acc = _run([(3.0, 1.0)] * 1000)
    assert acc.participation == pytest.approx(0.75)


def test_nothing_moved_is_not_measured() -> None:
    acc = _run([(0.0, 0.0)] * 1000 + [(MIN_WORK_J / 4, 0.0)])
    assert acc.participation is None and acc.as_dict()["participation"] is None


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=200), st.floats(1.0, 10.0))
def test_properties(pairs, k) -> None:
    """Bounded in [0, 1]; unchanged when both powers scale alike (it is a share); the
    patient's share grows when only the patient does more; swapping the actors
    gives 1 − participation."""
    acc = _run(pairs)
    p = acc.participation
    if p is None:
        return
    assert 0.0 <= p <= 1.0
    assert _run([(k * a, k * b) for a, b in pairs]).participation == pytest.approx(p, abs=1e-9)
    more = _run([(a + 1.0, b) for a, b in pairs]).participation
    assert more is not None and more >= p - 1e-12
    swapped = _run([(b, a) for a, b in pairs]).participation
    assert swapped == pytest.approx(1.0 - p, abs=1e-9)


def test_the_powers_follow_the_arm() -> None:
    """``P_p = F · J q̇`` (the handle moving along the push), ``P_r = (τ − G) · q̇``: a
    robot that only holds its own weight does no work for the patient."""
    robot = load_robot("ets-marse")
    q = np.radians([0, 20, 0, 60, 0, 0, 0])
    qd = np.radians([0, 0, 0, 30, 0, 0, 0])
    v = robot.jacobian(q, "handle") @ qd
    force = 10.0 * v / np.linalg.norm(v)  # pushing along the handle's motion
    p_patient, p_robot = powers(robot, q, qd, robot.gravity(q), force)
    assert p_patient == pytest.approx(10.0 * np.linalg.norm(v))
    assert p_robot == pytest.approx(0.0, abs=1e-9)
    tau = robot.gravity(q) + np.array([0, 0, 0, 2.0, 0, 0, 0])
    assert powers(robot, q, qd, tau, -force) == pytest.approx(
        (-10.0 * np.linalg.norm(v), 2.0 * math.radians(30))
    )
    assert powers(robot, q * np.nan, qd, tau, force) == (0.0, 0.0)
