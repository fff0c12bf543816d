"""The simulated patient's voluntary motion (``plant.human.VoluntaryMotion``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import (
    InvalidParameter,
    IsometricEffort,
    RelaxedPatient,
    SimConfig,
    SimulatedPlant,
    TissueParams,
    VoluntaryMotion,
    VoluntaryParams,
)
from tests.conftest import ASSESS_Q0

Q0 = np.radians(ASSESS_Q0)


@pytest.fixture
def plant_with(patient_plant):
    """The ideal plant (no noise) with ``motion``, powered; ``robot`` the device."""

    def make(motion):
        plant = patient_plant(motion, SimConfig.ideal())
        plant.configure()
        plant.activate()
        return plant, plant.robot

    return make


def _run(plant: SimulatedPlant, robot, seconds: float, damping: float = 2.0) -> list[float]:
    """The robot compensates only its own gravity and friction and adds viscous damping
    [N·m·s/rad]: what the patient does shows in the motion. Returns J4 [deg] per step."""
    out = []
    for _ in range(round(seconds / plant.dt)):
        tau = robot.gravity(plant.q) + robot.friction(plant.qd) - damping * plant.qd
        plant.step(tau)
        out.append(math.degrees(plant.q[3]))
    return out


def test_the_patient_moves_to_the_end_of_their_range_and_no_further(plant_with) -> None:
    p = VoluntaryParams.default()
    motion = VoluntaryMotion(p)
    plant, robot = plant_with(motion)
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


def test_without_motion_the_plant_is_unchanged(plant_with) -> None:
    a, robot = plant_with(None)
    b, _ = plant_with(VoluntaryMotion(VoluntaryParams.default()))  # relaxed, inside the range
    qa, qb = _run(a, robot, 0.3), _run(b, robot, 0.3)
    assert qa == qb


def test_bad_parameters_are_refused() -> None:
    p = VoluntaryParams.default()
    with pytest.raises(InvalidParameter):
        VoluntaryParams(p.upper, p.lower, p.max_torque)
    with pytest.raises(InvalidParameter):
        VoluntaryMotion(p).instruct(Q0, 3, 2)


def test_the_passive_range_holds_the_active_one_inside_the_device() -> None:
    """A passive range is at least the active one, and the device never hides it."""
    from plant import load_robot
    from plant.human import PASSIVE_ROM_DEG, TRUE_ROM_DEG

    robot = load_robot("ets-marse")
    lo_dev, hi_dev = np.degrees(robot.lower), np.degrees(robot.upper)
    for j, ((plo, phi), (alo, ahi)) in enumerate(zip(PASSIVE_ROM_DEG, TRUE_ROM_DEG, strict=True)):
        assert plo <= alo and phi >= ahi, j
        assert plo >= lo_dev[j] + 4.0 and phi <= hi_dev[j] - 4.0, j


def test_a_relaxed_patient_resists_only_past_the_passive_range() -> None:
    tissue = TissueParams.default()
    patient = RelaxedPatient(tissue)
    patient.instruct(Q0, 3, +1)  # told anything, they stay relaxed
    q = Q0.copy()
    q[3] = tissue.upper[3] - math.radians(0.5)  # just inside: nothing
    assert np.allclose(patient.torque(q, np.zeros(7), np.ones(7)), 0.0)
    q[3] = tissue.upper[3] + math.radians(2.0)
    tau = patient.torque(q, np.zeros(7), np.ones(7))
    assert tau[3] == pytest.approx(-tissue.k[3] * math.radians(2.0))
    assert np.count_nonzero(tau) == 1
    q[3] = tissue.lower[3] - math.radians(1.0)
    assert patient.torque(q, np.zeros(7), np.zeros(7))[3] > 0.0  # pushes back up


def test_an_isometric_push_rises_to_the_patients_maximum_and_rests() -> None:
    effort = IsometricEffort.default()
    dt = 1e-3
    effort.instruct(Q0, 3, +1)
    assert not effort.relaxed
    taus = [effort.torque(Q0, np.zeros(7), np.zeros(7)) for _ in range(4000)]
    assert taus[0][3] < 0.1 * effort.max_torque[3, 1]  # it rises, no step
    assert taus[-1][3] == pytest.approx(effort.max_torque[3, 1], rel=1e-3)  # the plateau
    assert max(t[3] for t in taus) <= effort.max_torque[3, 1] + 1e-12
    assert np.allclose(np.delete(taus[-1], 3), 0.0)  # every other joint relaxed
    k63 = next(
        k for k, t in enumerate(taus) if t[3] >= (1 - math.exp(-1)) * effort.max_torque[3, 1]
    )
    assert k63 * dt == pytest.approx(0.3, abs=0.01)  # the declared rise time
    effort.instruct(Q0, 3, -1)
    for _ in range(4000):
        tau = effort.torque(Q0, np.zeros(7), np.zeros(7))
    assert tau[3] == pytest.approx(-effort.max_torque[3, 0], rel=1e-3)  # the other way
    effort.relax()
    for _ in range(4000):
        tau = effort.torque(Q0, np.zeros(7), np.zeros(7))
    assert abs(tau[3]) < 1e-3 and effort.relaxed


def test_bad_tissue_and_effort_parameters_are_refused() -> None:
    t = TissueParams.default()
    with pytest.raises(InvalidParameter):
        TissueParams(t.upper, t.lower, t.k)
    with pytest.raises(InvalidParameter):
        TissueParams(t.lower, t.upper, -t.k)
    with pytest.raises(InvalidParameter):
        IsometricEffort(np.ones(7), t)  # one value a joint: a direction is missing
    with pytest.raises(InvalidParameter):
        IsometricEffort.default().instruct(Q0, 7, 1)
