"""Active range of motion with the robot transparent (``control.assessment``), closed
loop on the simulated arm with the session's controller and safety layer (fast clock)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.runner import ControlLoop, FastClock
from app.safety import Safety, SafetyConfig
from control.assessment import Phase, TransparentMode, rom_protocol
from control.base import InvalidGain
from control.controllers import make_controller, pretrained_rbf
from control.gains import default_gains, with_overrides
from control.performance import Envelope
from control.references import Limits
from plant import (
    JointState,
    PatientProfile,
    SimConfig,
    SimulatedPlant,
    VoluntaryMotion,
    VoluntaryParams,
    load_robot,
)

Q0 = np.radians([0.0, 20.0, 0.0, 60.0, 0.0, 0.0, 0.0])


def _assess(joints: list[int], params: VoluntaryParams) -> tuple[TransparentMode, Safety]:
    """Run the protocol as the runtime does: the session's default controller, the
    safety layer on the device's limits, the patient told each phase as it starts."""
    patient = PatientProfile()
    robot = load_robot("ets-marse", patient)
    limits = Limits.for_patient(robot)
    plant = SimulatedPlant(robot, SimConfig(dt=1e-3), patient, q0=Q0)
    assert plant.human is not None
    motion = plant.human.motion = VoluntaryMotion(params)
    gains = default_gains("rbf-ftsmc-pp", 7)
    rbf, _ = pretrained_rbf(robot, gains)
    gains = with_overrides(gains, w_max=3.0 * float(np.linalg.norm(rbf.weights)) + 1.0)
    ctrl = make_controller("rbf-ftsmc-pp", robot, gains=gains, rbf=rbf)
    env = Envelope(gains.phi0, gains.phif, gains.alpha)
    safety = Safety(
        SafetyConfig.for_robot(robot, lower=limits.lower, upper=limits.upper), robot, 1e-3
    )
    mode = TransparentMode(robot, limits, rom_protocol(joints))
    loop = ControlLoop(
        plant, ctrl, mode, safety=safety, phi=lambda t: env.at(t)[0], clock=FastClock()
    )
    loop.start()
    told = -1
    for _ in range(round(mode.duration / 1e-3) + 10):
        if mode.done or not safety.ok:
            break
        if mode.phase_index != told and mode.phase is not None:
            told = mode.phase_index
            motion.instruct(plant.q.copy(), mode.phase.joint, mode.phase.direction)
        loop.cycle()
    return mode, safety


@pytest.mark.parametrize("joints", [[1, 3, 6], [4]])
def test_measured_active_rom_is_within_5_degrees_of_the_true_range(joints) -> None:
    params = VoluntaryParams.default()
    mode, safety = _assess(joints, params)
    assert safety.ok, safety.fault
    assert mode.done
    r = mode.results()
    for j in range(7):
        if j not in joints:
            assert r["lower_deg"][j] is None and r["upper_deg"][j] is None
            continue
        assert abs(r["lower_deg"][j] - math.degrees(params.lower[j])) < 5.0, j
        assert abs(r["upper_deg"][j] - math.degrees(params.upper[j])) < 5.0, j


def test_a_narrower_patient_measures_narrower() -> None:
    """The result follows the patient, not the protocol: elbow limited to 20–80°."""
    base = VoluntaryParams.default()
    lo, hi = base.lower.copy(), base.upper.copy()
    lo[3], hi[3] = math.radians(20.0), math.radians(80.0)
    params = VoluntaryParams(lo, hi, base.max_torque)
    mode, safety = _assess([3], params)
    assert safety.ok, safety.fault
    r = mode.results()
    assert abs(r["lower_deg"][3] - 20.0) < 5.0
    assert abs(r["upper_deg"][3] - 80.0) < 5.0


def test_a_relaxed_patient_moves_nothing() -> None:
    """Transparency without effort: the reference holds (no drift, no runaway)."""
    patient = PatientProfile()
    robot = load_robot("ets-marse", patient)
    mode = TransparentMode(robot, Limits.for_patient(robot), rom_protocol([3], move_s=2.0))
    tau = robot.inverse_dynamics(Q0, np.zeros(7), np.zeros(7))  # exactly what it needs
    s = JointState(0.0, Q0.copy(), np.zeros(7), tau)
    mode.reset(s)
    for k in range(1, round(mode.duration / 1e-3) + 2):
        ref = mode.update(k * 1e-3, 1e-3, JointState(k * 1e-3, Q0.copy(), np.zeros(7), tau))
    assert np.allclose(ref.q, Q0, atol=1e-9)
    assert mode.done


def test_a_push_moves_only_the_instructed_joint() -> None:
    robot = load_robot("ets-marse")
    mode = TransparentMode(robot, Limits.for_patient(robot), (Phase(3, 1, 5.0),))
    tau = robot.inverse_dynamics(Q0, np.zeros(7), np.zeros(7))
    mode.reset(JointState(0.0, Q0.copy(), np.zeros(7), tau))
    push = np.full(7, 2.0)  # the patient adds 2 N·m on every joint: τ_measured drops
    q = Q0.copy()
    for k in range(1, 1000):
        ref = mode.update(k * 1e-3, 1e-3, JointState(k * 1e-3, q, np.zeros(7), tau - push))
        q = ref.q.copy()
    assert ref.q[3] > Q0[3] + 0.05  # the elbow follows the push
    assert np.allclose(np.delete(ref.q, 3), np.delete(Q0, 3))
    assert abs(ref.qd[3]) <= mode.max_speed + 1e-12


def test_bad_protocols_are_refused() -> None:
    with pytest.raises(InvalidGain):
        rom_protocol([])
    with pytest.raises(InvalidGain):
        rom_protocol([3, 3])
    robot = load_robot("ets-marse")
    with pytest.raises(InvalidGain):
        TransparentMode(robot, Limits.for_patient(robot), (Phase(9, 1, 1.0),))
