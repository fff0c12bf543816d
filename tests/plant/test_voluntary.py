"""The simulated patient's voluntary motion (``plant.human.VoluntaryMotion``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import (
    InvalidParameter,
    PatientProfile,
    SimConfig,
    SimulatedPlant,
    VoluntaryMotion,
    VoluntaryParams,
    load_robot,
)

Q0 = np.radians([0.0, 20.0, 0.0, 60.0, 0.0, 0.0, 0.0])


def _plant(motion: VoluntaryMotion | None) -> tuple[SimulatedPlant, object]:
    patient = PatientProfile()
    robot = load_robot("ets-marse", patient)
    plant = SimulatedPlant(robot, SimConfig.ideal(), patient, q0=Q0)
    assert plant.human is not None
    plant.human.motion = motion
    plant.configure()
    plant.activate()
    return plant, robot


def _run(plant: SimulatedPlant, robot, seconds: float, damping: float = 2.0) -> list[float]:
    """The robot compensates only its own gravity and friction and adds viscous damping
    [N·m·s/rad]: what the patient does shows in the motion. Returns J4 [deg] per step."""
    out = []
    for _ in range(round(seconds / plant.dt)):
        tau = robot.gravity(plant.q) + robot.friction(plant.qd) - damping * plant.qd
        plant.step(tau)
        out.append(math.degrees(plant.q[3]))
    return out


def test_the_patient_moves_to_the_end_of_their_range_and_no_further() -> None:
    p = VoluntaryParams.default()
    motion = VoluntaryMotion(p)
    plant, robot = _plant(motion)
    motion.instruct(plant.q.copy(), 3, +1)
    up = _run(plant, robot, 3.0)
    top = math.degrees(p.upper[3])
    assert up[-1] > top - 0.5  # they get there
    assert up[-1] < top + math.degrees(p.end_feel) + 0.2  # the tissue stops them (at rest)
    assert max(up) < top + 5.0  # arriving fast on a nearly free arm, it overshoots a little
    motion.instruct(plant.q.copy(), 3, -1)
    down = _run(plant, robot, 5.0)
    bottom = math.degrees(p.lower[3])
    assert down[-1] < bottom + 0.5
    assert down[-1] > bottom - math.degrees(p.end_feel) - 0.2
    assert min(down) > bottom - 5.0
    # the joints not instructed stay where they were (the patient holds their arm)
    assert np.degrees(np.abs(plant.q[[0, 1, 2]] - Q0[[0, 1, 2]])).max() < 2.0


def test_a_relaxed_patient_does_not_move_and_the_tissue_resists_past_the_range() -> None:
    p = VoluntaryParams.default()
    motion = VoluntaryMotion(p)
    q = Q0.copy()
    assert np.allclose(motion.torque(q, np.zeros(7), np.ones(7)), 0.0)  # relaxed, in range
    q[3] = p.upper[3] + math.radians(2.0)
    tau = motion.torque(q, np.zeros(7), np.zeros(7))
    assert tau[3] == pytest.approx(-p.tissue_k[3] * math.radians(2.0))
    assert np.count_nonzero(tau) == 1


def test_the_drive_is_bounded() -> None:
    p = VoluntaryParams.default()
    motion = VoluntaryMotion(p)
    motion.instruct(Q0, 3, -1)
    tau = motion.torque(Q0, np.zeros(7), np.zeros(7))
    assert tau[3] == pytest.approx(-p.max_torque[3])
    assert np.allclose(np.delete(tau, 3), 0.0)  # every other joint holds at its posture


def test_without_motion_the_plant_is_unchanged() -> None:
    a, robot = _plant(None)
    b, _ = _plant(VoluntaryMotion(VoluntaryParams.default()))  # relaxed, inside the range
    qa, qb = _run(a, robot, 0.3), _run(b, robot, 0.3)
    assert qa == qb


def test_bad_parameters_are_refused() -> None:
    p = VoluntaryParams.default()
    with pytest.raises(InvalidParameter):
        VoluntaryParams(p.upper, p.lower, p.max_torque)
    with pytest.raises(InvalidParameter):
        VoluntaryMotion(p).instruct(Q0, 3, 2)
