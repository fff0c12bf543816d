"""Active range of motion with the robot transparent (``control.assessment``), closed
loop on the simulated arm with the session's controller and safety layer (fast clock)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.runner import ControlLoop, FastClock
from app.safety import Safety, SafetyConfig
from control.assessment import (
    PASSIVE_THRESHOLD,
    IsometricMode,
    PassiveRomMode,
    Phase,
    TransparentMode,
    assessment_mode,
    rom_protocol,
)
from control.base import InvalidGain
from control.controllers import make_controller, pretrained_rbf
from control.gains import default_gains, with_overrides
from control.performance import Envelope
from control.references import Limits
from plant import (
    IsometricEffort,
    JointState,
    PatientProfile,
    RelaxedPatient,
    TissueParams,
    VoluntaryMotion,
    VoluntaryParams,
    human_loads,
    load_robot,
)
from tests.conftest import ASSESS_Q0

Q0 = np.radians(ASSESS_Q0)


def _closed_loop(plant, mode_of) -> tuple:
    """Run an assessment as the runtime does: the session's default controller, the
    safety layer on the mode's limits, the patient told each phase as it starts.
    ``mode_of(robot, limits)`` builds the mode; returns ``(mode, safety)``."""
    robot = plant.robot
    limits = Limits.for_patient(robot)
    motion = plant.human.motion
    gains = default_gains("rbf-ftsmc-pp", 7)
    rbf, _ = pretrained_rbf(robot, gains)
    gains = with_overrides(gains, w_max=3.0 * float(np.linalg.norm(rbf.weights)) + 1.0)
    ctrl = make_controller("rbf-ftsmc-pp", robot, gains=gains, rbf=rbf)
    env = Envelope(gains.phi0, gains.phif, gains.alpha)
    safety = Safety(
        SafetyConfig.for_robot(robot, lower=limits.lower, upper=limits.upper), robot, 1e-3
    )
    mode = mode_of(robot, limits)
    loop = ControlLoop(
        plant, ctrl, mode, safety=safety, phi=lambda t: env.at(t)[0], clock=FastClock()
    )
    loop.start()
    told = -1
    for _ in range(400_000):  # bounded: 400 s of the simulated arm
        if mode.done or not safety.ok:
            break
        if mode.phase_index != told and mode.phase is not None:
            told = mode.phase_index
            motion.instruct(plant.q.copy(), mode.phase.joint, mode.phase.direction)
        loop.cycle()
    return mode, safety


@pytest.fixture
def assess(patient_plant):
    """Active ROM of ``joints`` on a patient moving with ``params``."""

    def run(joints: list[int], params: VoluntaryParams) -> tuple:
        plant = patient_plant(VoluntaryMotion(params))
        return _closed_loop(plant, lambda r, lim: TransparentMode(r, lim, rom_protocol(joints)))

    return run


def _arm_model(robot, profile: PatientProfile):
    """The device with the patient's arm as a record of ``profile`` estimates it."""
    return robot.with_loads(human_loads(robot.meta["params"], profile))


@pytest.mark.parametrize("joints", [[1, 3, 6], [4]])
def test_measured_active_rom_is_within_5_degrees_of_the_true_range(assess, joints) -> None:
    params = VoluntaryParams.default()
    mode, safety = assess(joints, params)
    assert safety.ok, safety.fault
    assert mode.done
    r = mode.results()
    for j in range(7):
        if j not in joints:
            assert r["lower_deg"][j] is None and r["upper_deg"][j] is None
            continue
        assert abs(r["lower_deg"][j] - math.degrees(params.lower[j])) < 5.0, j
        assert abs(r["upper_deg"][j] - math.degrees(params.upper[j])) < 5.0, j


def test_a_narrower_patient_measures_narrower(assess) -> None:
    """The result follows the patient, not the protocol: elbow limited to 20–80°."""
    base = VoluntaryParams.default()
    lo, hi = base.lower.copy(), base.upper.copy()
    lo[3], hi[3] = math.radians(20.0), math.radians(80.0)
    params = VoluntaryParams(lo, hi, base.max_torque)
    mode, safety = assess([3], params)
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


# ------------------------------------------------------------------ passive ROM
# The simulated patient's *true passive range* is ``TissueParams.lower/upper``: the
# angles past which their tissues resist (zero torque inside, ``k`` N·m/rad past it).
# The sweep stops once the resistance reaches ``PASSIVE_THRESHOLD``, i.e. at about
# threshold / k (0.6–1°) past the true end, plus the estimate's filter lag at 10°/s.


def test_passive_rom_is_within_5_degrees_of_the_true_passive_range(patient_plant) -> None:
    """Every joint, on a patient whose arm is 20 % heavier than their record says (the
    mode's arm-weight estimate is off: the baseline and threshold must carry it)."""
    tissue = TissueParams.default()
    plant = patient_plant(RelaxedPatient(tissue), profile=PatientProfile(mass_kg=90.0))
    joints = list(range(7))
    seen: list[float] = []

    def mode_of(robot, limits):
        mode = PassiveRomMode(robot, limits, joints, _arm_model(robot, PatientProfile()))
        seen.append(mode.duration)
        return mode

    mode, safety = _closed_loop(plant, mode_of)
    assert safety.ok, safety.fault
    assert mode.done and mode.progress == 1.0
    r = mode.results()
    for j in joints:
        assert abs(r["lower_deg"][j] - math.degrees(tissue.lower[j])) < 5.0, j
        assert abs(r["upper_deg"][j] - math.degrees(tissue.upper[j])) < 5.0, j
        assert r["lower_end"][j] == r["upper_end"][j] == "resistance", j
    assert mode.duration < sum(p.duration for p in mode.protocol)  # sweeps ended early


def test_a_stiffer_patient_measures_narrower_and_the_wall_ends_a_free_sweep(
    patient_plant,
) -> None:
    """Elbow: passive range 20–80° measures 20–80°; a wrist free past the device's
    limit is stopped by the wall (the device's limit less the 2° margin), in words."""
    base = TissueParams.default()
    lo, hi = base.lower.copy(), base.upper.copy()
    lo[3], hi[3] = math.radians(20.0), math.radians(80.0)
    hi[6] = math.radians(90.0)  # past the device's 60°
    plant = patient_plant(RelaxedPatient(TissueParams(lo, hi, base.k)))
    model = _arm_model(plant.robot, PatientProfile())
    mode, safety = _closed_loop(plant, lambda r, lim: PassiveRomMode(r, lim, [3, 6], model))
    assert safety.ok, safety.fault
    res = mode.results()
    assert abs(res["lower_deg"][3] - 20.0) < 5.0 and abs(res["upper_deg"][3] - 80.0) < 5.0
    assert res["upper_end"][6] == "limit"
    assert res["upper_deg"][6] == pytest.approx(math.degrees(plant.robot.upper[6]) - 2.0, abs=0.5)
    assert res["lower_end"][6] == "resistance"
    assert res["lower_deg"][0] is None  # not assessed


def test_a_passive_sweep_moves_one_joint_at_the_declared_speed() -> None:
    """Open loop (the arm follows the reference exactly, no resistance): the sweep is
    at 10°/s, only the assessed joint moves, and it comes back where it started."""
    robot = load_robot("ets-marse")
    mode = PassiveRomMode(robot, Limits.for_patient(robot), [3])
    tau = robot.inverse_dynamics(Q0, np.zeros(7), np.zeros(7))
    mode.reset(JointState(0.0, Q0.copy(), np.zeros(7), tau))
    q, qd, peak, k = Q0.copy(), np.zeros(7), 0.0, 0
    while not mode.done and k < 100_000:
        k += 1
        ref = mode.update(k * 1e-3, 1e-3, JointState(k * 1e-3, q, qd, tau))
        q, qd = ref.q.copy(), ref.qd.copy()
        peak = max(peak, abs(float(ref.qd[3])))
        assert np.allclose(np.delete(ref.q, 3), np.delete(Q0, 3))
    assert mode.done
    assert peak == pytest.approx(math.radians(10.0), rel=1e-6)
    assert q[3] == pytest.approx(Q0[3], abs=1e-9)
    r = mode.results()  # no resistance anywhere: both walls
    assert r["upper_end"][3] == r["lower_end"][3] == "limit"


# ---------------------------------------------------------------- strength
# Tolerance: 10 % of the patient's maximum (the issue's). The push reaches its plateau
# in ~3 × 0.3 s, well inside the 4 s push; the 0.5 s window then averages the plateau;
# what is left is the estimate's error with the joint held still (the arm weight's
# error cancels against the rest just before, at the same pose; the 3 s rest lets the
# last push die away first). Measured: within 0.4 % on all seven joints.


def test_measured_strength_is_within_10_percent_of_the_true_maximum(patient_plant) -> None:
    effort = IsometricEffort.default()
    plant = patient_plant(effort, profile=PatientProfile(mass_kg=90.0))  # 20 % heavier
    joints = list(range(7))
    model = _arm_model(plant.robot, PatientProfile())
    mode, safety = _closed_loop(plant, lambda r, lim: IsometricMode(r, lim, joints, model))
    assert safety.ok, safety.fault
    assert mode.done
    r = mode.results()
    for j in joints:
        assert r["up_nm"][j] == pytest.approx(effort.max_torque[j, 1], rel=0.10), j
        assert r["down_nm"][j] == pytest.approx(effort.max_torque[j, 0], rel=0.10), j
        assert r["moved_deg"][j] < 1.0, j  # isometric: the robot held the joint
        mid = 0.5 * (math.degrees(mode.limits.lower[j]) + math.degrees(mode.limits.upper[j]))
        assert r["pose_deg"][j] == pytest.approx(mid, abs=0.1)  # the declared test pose


def test_strength_not_assessed_is_not_reported() -> None:
    robot = load_robot("ets-marse")
    mode = IsometricMode(robot, Limits.for_patient(robot), [3])
    tau = robot.inverse_dynamics(Q0, np.zeros(7), np.zeros(7))
    mode.reset(JointState(0.0, Q0.copy(), np.zeros(7), tau))
    r = mode.results()
    assert r["up_nm"] == [None] * 7 and r["pose_deg"] == [None] * 7  # nothing pushed yet


def test_a_weaker_patient_measures_weaker(patient_plant) -> None:
    base = IsometricEffort.default()
    weak = IsometricEffort(0.5 * base.max_torque, base.tissue)
    plant = patient_plant(weak)
    model = _arm_model(plant.robot, PatientProfile())
    mode, safety = _closed_loop(plant, lambda r, lim: IsometricMode(r, lim, [3], model))
    assert safety.ok, safety.fault
    r = mode.results()
    assert r["up_nm"][3] == pytest.approx(0.5 * base.max_torque[3, 1], rel=0.10)
    assert r["down_nm"][3] == pytest.approx(0.5 * base.max_torque[3, 0], rel=0.10)


def test_assessment_modes_refuse_bad_input() -> None:
    robot = load_robot("ets-marse")
    limits = Limits.for_patient(robot)
    for kind in ("rom-active", "rom-passive", "strength"):
        assert assessment_mode(kind, robot, limits, [3]).phase is None  # not started
        with pytest.raises(InvalidGain):
            assessment_mode(kind, robot, limits, [])
        with pytest.raises(InvalidGain):
            assessment_mode(kind, robot, limits, [3, 3])
    with pytest.raises(InvalidGain, match="joint 7"):
        assessment_mode("strength", robot, limits, [7])
    with pytest.raises(InvalidGain, match="unknown assessment"):
        assessment_mode("balance", robot, limits, [3])
    with pytest.raises(InvalidGain):
        PassiveRomMode(robot, limits, [3], threshold=PASSIVE_THRESHOLD[:3])
