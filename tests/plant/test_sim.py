"""The simulated plant: integration, stops, actuators, sensors, patient, faults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import (
    STOP_TOLERANCE_RAD,
    InvalidParameter,
    JointCommand,
    Lifecycle,
    LifecycleError,
    NaNSensor,
    PatientProfile,
    Pulse,
    Push,
    SimConfig,
    SimulatedPlant,
    Sinusoid,
    StaleSensor,
    Step,
    load_robot,
)
from plant.human import SPASTICITY_CATCH, winter_segments

PATIENT = PatientProfile(1.75, 75.0)
FREE = dict(friction=False, joint_stops=False, saturate=False)


def _active(plant: SimulatedPlant) -> SimulatedPlant:
    plant.configure()
    plant.activate()
    return plant


def _energy_drift(integrator: str, robot_name: str = "ets-marse", seconds: float = 5.0) -> float:
    robot = load_robot(robot_name)
    patient = PATIENT if robot_name == "ets-marse" else None
    sim = _active(SimulatedPlant(robot, SimConfig.ideal(integrator=integrator, **FREE), patient))
    q0 = np.radians([20, 60, -20, 70, 30, -10, 20]) if robot.n == 7 else np.array([0.2, 1.0])
    sim.reset(q0, np.full(robot.n, 0.5))
    e0, e_dev, ke_max = sim.energy(), 0.0, 0.0
    zero = JointCommand(np.zeros(robot.n))
    for _ in range(round(seconds / sim.dt)):
        sim.write(zero)
        e_dev = max(e_dev, abs(sim.energy() - e0))
        ke_max = max(ke_max, sim.true_robot.kinetic_energy(sim.q, sim.qd))
    return e_dev / ke_max


@pytest.mark.parametrize("integrator", ["ode3", "rk4"])
def test_energy_is_conserved_without_friction_torque_or_limits(integrator) -> None:
    """5 s at 1 ms, the 7-DoF arm + patient swinging freely under gravity."""
    assert _energy_drift(integrator) < 1e-4


def test_energy_conserved_on_the_consistent_two_link_arm() -> None:
    assert _energy_drift("ode3", "two-link-seed-consistent") < 1e-4


def test_ode3_is_third_order_accurate() -> None:
    """Halving dt divides the global error by ≈ 2³ (Bogacki–Shampine is order 3)."""
    robot = load_robot("two-link-seed-consistent")

    def final_q(dt: float) -> np.ndarray:
        sim = _active(SimulatedPlant(robot, SimConfig.ideal(dt=dt, **FREE)))
        sim.reset(np.array([0.2, 1.0]), np.array([1.0, -0.5]))
        for _ in range(round(0.5 / dt)):
            sim.write(JointCommand(np.zeros(2)))
        return sim.q.copy()

    ref = final_q(1e-4)
    e1 = np.abs(final_q(4e-3) - ref).max()
    e2 = np.abs(final_q(2e-3) - ref).max()
    assert 6.0 < e1 / e2 < 10.0


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("patient", [None, PATIENT])
def test_hard_limits_hold_under_saturating_torque(sign, patient) -> None:
    robot = load_robot("ets-marse")
    sim = _active(SimulatedPlant(robot, SimConfig(), patient, q0=0.5 * (robot.lower + robot.upper)))
    worst = 0.0
    for _ in range(2500):  # 2.5 s of full torque: every joint slams into a stop and stays
        sim.write(JointCommand(sign * 5.0 * robot.effort))  # saturated to the limit
        worst = max(worst, float(np.max(np.maximum(sim.q - robot.upper, robot.lower - sim.q))))
    assert worst <= STOP_TOLERANCE_RAD + 1e-12
    assert np.all(np.isfinite(sim.q))
    at_stop = (sim.q >= robot.upper - 1e-3) if sign > 0 else (sim.q <= robot.lower + 1e-3)
    assert at_stop.sum() >= 5  # most joints are actually pressed into their stop


def test_lifecycle_refuses_write_unless_active(ets) -> None:
    sim = SimulatedPlant(ets)
    assert sim.lifecycle is Lifecycle.UNCONFIGURED
    with pytest.raises(LifecycleError):
        sim.read()
    with pytest.raises(LifecycleError):
        sim.activate()
    sim.configure()
    with pytest.raises(LifecycleError, match="not active"):
        sim.write(JointCommand(np.zeros(7)))
    sim.activate()
    sim.write(JointCommand(np.zeros(7)))
    sim.deactivate()
    assert sim.lifecycle is Lifecycle.CONFIGURED
    with pytest.raises(LifecycleError):
        sim.write(JointCommand(np.zeros(7)))
    assert np.all(sim.qd == 0.0)  # brakes on


def test_wrong_command_shape_is_refused(ets) -> None:
    sim = _active(SimulatedPlant(ets))
    with pytest.raises(InvalidParameter, match=r"expected \(7,\)"):
        sim.write(JointCommand(np.zeros(6)))


def test_config_is_validated() -> None:
    with pytest.raises(InvalidParameter, match="integrator"):
        SimConfig(integrator="euler")
    with pytest.raises(InvalidParameter, match="dt"):
        SimConfig(dt=0.5)


def test_torque_saturation_and_first_order_lag(ets) -> None:
    sim = _active(
        SimulatedPlant(ets, SimConfig(lag_s=0.01), q0=np.radians([0, 30, 0, 60, 0, 0, 0]))
    )
    cmd = JointCommand(np.full(7, 100.0))
    for _ in range(10):  # one time constant
        sim.write(cmd)
    frac = sim.read().tau_measured / ets.effort
    assert np.allclose(frac, 1.0 - math.exp(-1.0), atol=1e-9)
    for _ in range(200):
        sim.write(cmd)
    assert np.allclose(sim.read().tau_measured, ets.effort, atol=1e-6)


def test_encoders_quantise_and_velocity_is_a_filtered_difference(consistent) -> None:
    cfg = SimConfig(friction=False, joint_stops=False, encoder_counts_per_rev=4096)
    sim = _active(SimulatedPlant(consistent, cfg, q0=np.array([0.1234567, 1.0])))
    s = sim.read()
    res = 2 * math.pi / 4096
    assert np.allclose(s.q / res, np.round(s.q / res), atol=1e-9)
    assert np.abs(s.q - sim.q).max() <= res / 2 + 1e-12
    # hold the arm with gravity compensation plus a constant-velocity push on J1:
    # the estimate converges to the true velocity (filter gain < 1 lags, then agrees)
    ideal = _active(SimulatedPlant(consistent, SimConfig(quantize=False, friction=False)))
    ideal.reset(np.array([0.0, 1.0]), np.array([0.5, 0.0]))
    for _ in range(300):
        q, qd = ideal.q, ideal.qd
        tau = consistent.inverse_dynamics(q, qd, np.zeros(2))
        st = ideal.step(tau)
    assert np.allclose(st.qd, ideal.qd, atol=1e-3)


def test_sensor_noise_is_reproducible_with_a_seed(ets) -> None:
    def samples(seed: int) -> np.ndarray:
        sim = _active(SimulatedPlant(ets, SimConfig(noise_std_rad=1e-3, seed=seed)))
        return np.array([sim.step(ets.gravity(sim.q)).q for _ in range(20)])

    a, b, c = samples(1), samples(1), samples(2)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_scripted_torque_events() -> None:
    assert Step(1.0, [2.0]).torque(0.5) is None
    assert Step(1.0, [2.0]).torque(1.5)[0] == 2.0  # type: ignore[index]
    p = Pulse(1.0, 0.1, [3.0])
    assert p.torque(0.99) is None and p.torque(1.05)[0] == 3.0 and p.torque(1.1) is None  # type: ignore[index]
    push = Push(0.0, 1.0, [10.0], ramp=0.1)
    vals = [push.torque(t)[0] for t in np.arange(0.0, 1.0, 0.01)]  # type: ignore[index]
    assert vals[0] == pytest.approx(0.0) and max(vals) == pytest.approx(10.0)
    assert np.all(np.abs(np.diff(vals)) < 2.6)  # smooth ramps, no jump
    sin = Sinusoid([2.0, 1.0], 1.0, [0.0, math.pi / 2])
    samples = np.array([sin.torque(t) for t in np.arange(0.0, 1.0, 1e-3)])
    assert np.allclose(np.abs(samples).max(axis=0), [2.0, 1.0], atol=1e-4)
    assert sin.torque(0.0)[1] == pytest.approx(1.0)


def test_disturbance_enters_the_dynamics(consistent) -> None:
    def run(dist: list) -> np.ndarray:
        sim = _active(SimulatedPlant(consistent, SimConfig.ideal(), disturbances=dist))
        sim.reset(np.array([0.0, 1.0]))
        for _ in range(200):
            sim.write(JointCommand(consistent.gravity(sim.q)))
        return sim.q.copy()

    base = run([])
    pushed = run([Step(0.0, [5.0, 0.0])])
    assert pushed[0] > base[0] + 0.01


def test_nan_and_stale_sensor_faults(ets) -> None:
    sim = _active(
        SimulatedPlant(ets, disturbances=[NaNSensor(0.01, 0.005, (3,)), StaleSensor(0.02, 0.005)])
    )
    seen_nan, seqs = False, []
    for _ in range(30):
        s = sim.step(ets.gravity(sim.q))
        if np.isnan(s.q).any():
            seen_nan = True
            assert np.isnan(s.q[3]) and np.isnan(s.qd[3])
            assert np.isfinite(np.delete(s.q, 3)).all()
        seqs.append(s.seq)
    assert seen_nan
    assert len(seqs) - len(set(seqs)) >= 4  # stale: the same sample repeated
    assert np.isfinite(sim.q).all()  # the true state is untouched


def test_winter_segments_match_plant_md() -> None:
    ua, fa, hand = winter_segments(PATIENT)
    assert (round(ua.length, 3), round(ua.mass, 1)) == (0.326, 2.1)
    assert (round(fa.length, 3), round(fa.mass, 1)) == (0.256, 1.2)
    assert (round(hand.length, 3), round(hand.mass, 2)) == (0.189, 0.45)


def test_patient_profile_validation() -> None:
    with pytest.raises(InvalidParameter, match="mas_level"):
        PatientProfile(mas_level=5)
    with pytest.raises(InvalidParameter, match="height_m"):
        PatientProfile(height_m=float("nan"))
    with pytest.raises(InvalidParameter, match="tremor_hz"):
        PatientProfile(tremor_hz=12.0)


def test_spasticity_resists_fast_motion_only(ets) -> None:
    from plant import HumanArm

    arm = HumanArm(PatientProfile(mas_level=3), 7)
    slow = np.full(7, 0.5 * SPASTICITY_CATCH)
    fast = np.array([0, 1.5, 0, -1.5, 0, 0, 0.0])
    assert np.allclose(arm.involuntary_torque(0.0, slow), 0.0)
    tau = arm.involuntary_torque(0.0, fast)
    assert tau[1] < 0 < tau[3]  # opposes the motion
    assert np.allclose(HumanArm(PatientProfile(mas_level=0)).involuntary_torque(0.0, fast), 0.0)


def test_tremor_has_the_profile_frequency() -> None:
    from plant import HumanArm

    arm = HumanArm(PatientProfile(tremor_amplitude_nm=0.5, tremor_hz=5.0), 7)
    t = np.arange(0, 4.0, 1e-3)
    sig = np.array([arm.involuntary_torque(ti, np.zeros(7))[3] for ti in t])
    freqs = np.fft.rfftfreq(t.size, 1e-3)
    assert freqs[np.argmax(np.abs(np.fft.rfft(sig)))] == pytest.approx(5.0, abs=0.25)
    assert np.abs(sig).max() == pytest.approx(0.5, rel=0.01)


def test_voluntary_handle_force_maps_through_jacobian_transpose(ets) -> None:
    q0 = np.radians([0, 45, 0, 60, 0, 0, 0])
    sim = _active(SimulatedPlant(ets, SimConfig.ideal(), PATIENT, q0=q0))
    assert sim.human is not None
    force = np.array([0.0, 0.0, 20.0])
    sim.human.set_force(force)
    hold = sim.true_robot.gravity(q0)
    x0 = ets.fk(q0)
    s = sim.step(hold)
    assert np.allclose(sim.tau_disturbance, ets.jacobian(q0).T @ force, atol=1e-9)
    assert np.allclose(s.handle_force, force)
    for _ in range(100):
        sim.step(hold)
    assert ets.fk(sim.q)[2] > x0[2] + 1e-3  # lifted by the push
