"""The patient's participation: the share of the movement's positive mechanical work that
the patient did, and their effort.

Two actors put mechanical power into the arm (the device and the patient's limb):

- the **patient**, through the handle: ``P_p = F · v`` [W], with ``F`` (3,) [N] the
  handle force the sensor measures (the patient's push, world frame) and ``v = J(q) q̇``
  [m/s] the handle's velocity (equivalently ``τ_p · q̇`` with ``τ_p = Jᵀ F`` [N·m]);
- the **robot**: ``P_r = (τ − G_d(q)) · q̇`` [W], with ``τ`` (n,) [N·m] the commanded
  torque and ``G_d`` the device's own weight: the robot holding *itself* up is not help
  to the patient, while holding up (or moving) the patient's arm is.

Each one's **positive work** is ``W⁺ = ∫ max(P, 0) dt`` [J]: the work it did to move the
arm, not the work it absorbed (resisting, braking: negative power counts as no help and
no effort). Then::

    participation = W_p⁺ / (W_p⁺ + W_r⁺)          ∈ [0, 1]

1 (100 %): the patient did all the work that moved the arm; 0: the robot did. It is
``None`` (not measured) while ``W_p⁺ + W_r⁺ < MIN_WORK_J``: nothing moved yet. The
device's inertia and friction are counted as the robot's (its model is not subtracted,
only its weight): a slight lean toward the robot, said here rather than hidden.

The patient's **effort** shown live is ``|F|`` [N], low-passed with ``EFFORT_TAU_S``.

:class:`ParticipationAccumulator` takes the two powers per period: O(1), a few floats,
no allocation. :func:`powers` computes them from the loop's quantities (one Jacobian and
one gravity evaluation, ≈ 7 µs on the 7-DoF arm here).

May import: ``numpy``, ``plant``'s public API.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from plant import Robot

__all__ = ["EFFORT_TAU_S", "MIN_WORK_J", "ParticipationAccumulator", "powers"]

Vec = npt.NDArray[np.float64]

MIN_WORK_J = 1e-3
"""Below 1 mJ of positive work in all, nothing has moved: participation is not measured."""
EFFORT_TAU_S = 0.2
"""The live effort's low-pass time constant [s]."""


def powers(robot: Robot, q: Vec, qd: Vec, tau: Vec, force: Vec) -> tuple[float, float]:
    """``(P_p, P_r)`` [W] this period (see the module docstring). A non-finite input
    gives ``(0, 0)``: a sample that cannot be trusted moves no work."""
    if not (np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(force).all()):
        return 0.0, 0.0
    v = robot.jacobian(q, "handle") @ qd
    p_patient = float(force @ v)
    p_robot = float((tau - robot.gravity(q)) @ qd)
    if not (math.isfinite(p_patient) and math.isfinite(p_robot)):
        return 0.0, 0.0
    return p_patient, p_robot


class ParticipationAccumulator:
    """Positive work of the patient and of the robot, and the patient's effort, summed
    over a session (:meth:`add` once per period)."""

    def __init__(self, effort_tau: float = EFFORT_TAU_S) -> None:
        self.effort_tau = float(effort_tau)
        self.reset()

    def reset(self) -> None:
        self.work_patient = 0.0  # W_p⁺ [J]
        self.work_robot = 0.0  # W_r⁺ [J]
        self.effort = 0.0  # |F| low-passed [N]

    def add(self, dt: float, p_patient: float, p_robot: float, force_n: float = 0.0) -> None:
        """One period of ``dt`` [s]: the powers [W] and the handle force's size [N]."""
        if p_patient > 0.0:
            self.work_patient += p_patient * dt
        if p_robot > 0.0:
            self.work_robot += p_robot * dt
        if math.isfinite(force_n):
            self.effort += (force_n - self.effort) * min(1.0, dt / self.effort_tau)

    @property
    def participation(self) -> float | None:
        """``W_p⁺ / (W_p⁺ + W_r⁺)`` in [0, 1], or ``None`` before anything moved."""
        total = self.work_patient + self.work_robot
        if total < MIN_WORK_J:
            return None
        return self.work_patient / total

    def as_dict(self) -> dict[str, float | None]:
        p = self.participation
        return {
            "participation": None if p is None else round(p, 4),
            "work_patient_j": round(self.work_patient, 4),
            "work_robot_j": round(self.work_robot, 4),
            "effort_n": round(self.effort, 2),
        }
