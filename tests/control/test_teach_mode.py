"""Teach mode's transparency (``TransparentMode(all_free=True)``): every joint follows
the torque the hands put on the arm, each within its walls; an assessment's mode frees
the instructed joint only. And the simulated therapist's hand
(``plant.human.TherapistHand``): its path, its pause, its bounded grip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.assessment import Phase, TransparentMode
from control.references import Limits
from plant import JointState, TherapistHand, load_robot

POSE = np.radians([0.0, 20.0, 0.0, 60.0, 0.0, 0.0, 0.0])


def _run(mode: TransparentMode, robot, push: np.ndarray, seconds: float) -> np.ndarray:
    """The reference after ``seconds`` of the hands pushing ``push`` (n,) [N·m], the arm
    following its reference exactly; the actuators give the device's own dynamics less
    the push (so ``τ̂p`` is the push)."""
    dt = 1e-3
    q = POSE.copy()
    mode.reset(JointState(0.0, q.copy(), np.zeros(7), np.zeros(7), np.zeros(3), 0))
    qd = np.zeros(7)
    for k in range(1, round(seconds / dt) + 1):
        tau = robot.inverse_dynamics(q, qd, mode.qdd) - push
        ref = mode.update(k * dt, dt, JointState(k * dt, q.copy(), qd.copy(), tau, np.zeros(3), k))
        q, qd = ref.q.copy(), ref.qd.copy()
    return q


def test_teach_mode_frees_every_joint_and_an_assessment_one() -> None:
    robot = load_robot("ets-marse")
    limits = Limits.for_patient(robot)
    push = np.zeros(7)
    push[[1, 3, 6]] = [6.0, -4.0, 1.0]  # shoulder flexion up, elbow down, wrist up
    teach = TransparentMode(robot, limits, (Phase(0, 0, 5.0),), all_free=True)
    moved = np.degrees(_run(teach, robot, push, 1.0) - POSE)
    assert moved[1] > 5.0 and moved[3] < -5.0 and moved[6] > 5.0
    np.testing.assert_allclose(moved[[0, 2, 4, 5]], 0.0, atol=1e-9)  # not pushed: still
    one = TransparentMode(robot, limits, (Phase(3, 1, 5.0),))  # the elbow instructed
    moved = np.degrees(_run(one, robot, push, 1.0) - POSE)
    assert moved[3] < -5.0
    np.testing.assert_allclose(moved[[1, 6]], 0.0, atol=1e-9)


def test_teach_mode_stops_at_the_walls_and_within_the_speed_cap() -> None:
    robot = load_robot("ets-marse")
    lower = np.radians([-30, -20, -60, 5, -70, -20, -40])
    upper = np.radians([100, 120, 55, 70, 70, 15, 50])  # the elbow up to 70° only
    limits = Limits.for_patient(robot, lower=lower, upper=upper)
    mode = TransparentMode(robot, limits, (Phase(0, 0, 10.0),), all_free=True)
    push = np.zeros(7)
    push[3] = 9.0  # hard, toward the elbow's upper limit
    q = _run(mode, robot, push, 4.0)
    assert q[3] <= upper[3] - math.radians(2.0) + 1e-12  # the wall: 2° inside the range
    assert q[3] > upper[3] - math.radians(2.5)
    assert np.all(np.abs(mode.qd) <= mode.max_speed + 1e-12)


def test_the_therapists_hand_follows_its_path_and_stands_still_while_paused() -> None:
    t = np.array([0.0, 1.0, 2.0])
    q = np.zeros((3, 7))
    q[:, 3] = [0.0, 1.0, 1.0]
    hand = TherapistHand(t, q, kp=100.0, kd=0.0)
    here, still = np.zeros(7), np.zeros(7)
    gravity = np.full(7, 0.5)
    np.testing.assert_array_equal(hand.torque(5.0, here, still, gravity), 0.0)  # not begun
    hand.begin(10.0)
    q_d, v_d = hand.target(10.5)
    assert q_d[3] == pytest.approx(0.5) and v_d[3] == pytest.approx(1.0)
    hand.pause(10.5)
    q_p, v_p = hand.target(20.0)
    assert q_p[3] == pytest.approx(0.5) and v_p[3] == 0.0  # holds where it paused
    hand.resume(20.0)
    assert hand.target(20.25)[0][3] == pytest.approx(0.75)  # on from there
    assert hand.target(99.0)[0][3] == pytest.approx(1.0)  # the end, held
    tau = hand.torque(20.25, here, still, gravity)
    assert tau[3] == pytest.approx(0.5 + 15.0)  # its grip is bounded (15 N·m at the elbow)
    assert tau[0] == pytest.approx(0.5)  # holds the arm's weight


def test_a_range_narrowed_while_teaching_is_a_wall_at_once() -> None:
    """``tighten`` (a live ROM edit) moves the walls every joint's admittance brakes for,
    in teach mode as in an assessment's: the elbow, pushed hard, slows down to stop at
    the new wall, its reference never changing speed faster than ``acceleration`` (the
    last-resort clip at the wall alone would stop it dead: a step in velocity)."""
    robot = load_robot("ets-marse")
    limits = Limits.for_patient(robot)
    mode = TransparentMode(robot, limits, (Phase(0, 0, 10.0),), all_free=True)
    upper = limits.upper.copy()
    upper[3] = POSE[3] + math.radians(10.0)  # the elbow: 10° above where it starts
    mode.tighten(limits.lower.copy(), upper)
    push = np.zeros(7)
    push[3] = 9.0  # hard toward it
    dt, q, qd = 1e-3, POSE.copy(), np.zeros(7)
    mode.reset(JointState(0.0, q.copy(), qd.copy(), np.zeros(7), np.zeros(3), 0))
    worst = 0.0
    for k in range(1, 3001):
        tau = robot.inverse_dynamics(q, qd, mode.qdd) - push
        ref = mode.update(k * dt, dt, JointState(k * dt, q.copy(), qd.copy(), tau, np.zeros(3), k))
        q, qd = ref.q.copy(), ref.qd.copy()
        worst = max(worst, abs(ref.qdd[3]))
    assert q[3] <= upper[3] + 1e-12
    assert q[3] > upper[3] - math.radians(1.0)  # it got there: the push was free to move it
    assert worst <= mode.a_max * (1 + 1e-9)
