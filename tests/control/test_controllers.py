"""The named controllers: registry, gains, the laws' design property, closed loop, bad data."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import plant
from control.base import Controller, InvalidGain, RefSample
from control.controllers import (
    CONTROLLER_NAMES,
    CompositeController,
    make_controller,
    pretrained_rbf,
)
from control.gains import GAIN_TYPES, FtsmcGains, NftsmcGains, default_gains, with_overrides
from control.performance import Envelope, inverse_transform, transform
from control.reaching import reaching
from control.surface import sig
from plant import JointState, NaNSensor, Pulse, Push, SimConfig, SimulatedPlant, StaleSensor, Step

Vec = np.ndarray


@pytest.fixture(scope="module")
def arm() -> plant.Robot:
    return plant.load_robot("two-link-seed-consistent")


@pytest.fixture(scope="module")
def ets() -> plant.Robot:
    return plant.load_robot("ets-marse")


def seed_ref(t: float) -> RefSample:
    """The seed's 2-DoF reference, eqs 51-52, with its exact derivatives."""
    a, b = math.exp(-4 * t), math.exp(-t)
    return RefSample(
        np.array([0.35 * a - 1.4 * b + 1.25, -0.25 * a + b + 1.25]),
        np.array([-1.4 * a + 1.4 * b, a - b]),
        np.array([5.6 * a - 1.4 * b, -4.0 * a + b]),
    )


def state(t: float, q: Vec, qd: Vec, seq: int = 0) -> JointState:
    n = len(q)
    return JointState(t, np.asarray(q, float), np.asarray(qd, float), np.zeros(n), np.zeros(3), seq)


def run(
    ctrl: Controller,
    robot: plant.Robot,
    ref: Callable[[float], RefSample],
    q0: Vec,
    seconds: float,
    cfg: SimConfig | None = None,
    disturbances: tuple = (),
) -> dict[str, np.ndarray]:
    """Closed loop: read → update → write at 1 kHz; returns the logged diagnostics."""
    p = SimulatedPlant(robot, cfg or SimConfig.ideal(), disturbances=disturbances, q0=q0)
    p.configure()
    p.activate()
    s = p.read()
    ctrl.reset(s)
    log: dict[str, list] = {k: [] for k in ("tau", "e", "phi", "viol", "in_fault", "stale")}
    for _ in range(round(seconds / p.dt)):
        cmd = ctrl.update(s.t, p.dt, s, ref(s.t))
        d = ctrl.diag
        log["tau"].append(cmd.tau.copy())
        log["e"].append(d.e.copy())
        log["phi"].append(d.phi.copy())
        log["viol"].append(d.violation.copy())
        log["in_fault"].append(d.input_fault)
        log["stale"].append(d.stale)
        p.write(cmd)
        s = p.read()
    return {k: np.array(v) for k, v in log.items()}


# ------------------------------------------------------------------ registry, gains
def test_registry_names_and_protocol(arm: plant.Robot, ets: plant.Robot) -> None:
    assert CONTROLLER_NAMES == (
        "rbf-ftsmc-pp",
        "rbf-ftsmc-pp-hardened",
        "ftsmc-pp",
        "ftsmc",
        "nftsmc",
        "fxtsmc",
        "pd-gravity",
        "computed-torque",
        "computed-torque-dob",
    )
    for robot in (arm, ets):
        for name in CONTROLLER_NAMES:
            c = make_controller(name, robot)
            assert isinstance(c, Controller)
            assert c.name == name and c.n == robot.n


def test_variants_are_one_law(arm: plant.Robot) -> None:
    """The paper's three variants are configurations of one class, not copies."""
    cs = [make_controller(n, arm) for n in ("rbf-ftsmc-pp", "ftsmc-pp", "ftsmc")]
    assert all(type(c) is CompositeController for c in cs)
    st_ = [c.structure for c in cs]  # type: ignore[attr-defined]
    assert [(s.transform, s.compensator) for s in st_] == [
        (True, "rbf"),
        (True, "model"),
        (False, "model"),
    ]


@pytest.mark.parametrize(
    ("name", "overrides", "match"),
    [
        ("rbf-ftsmc-pp", dict(kk=1.0), r"unknown gain\(s\) \['kk'\]"),
        ("rbf-ftsmc-pp", dict(k=-1.0), r"FtsmcGains.k .* J1 = -1 must be in \(0, 2000\]"),
        ("rbf-ftsmc-pp", dict(k=1e300), r"FtsmcGains.k .* J1 = 1e\+300 must be in \(0, 2000\]"),
        ("rbf-ftsmc-pp", dict(w_max=1e6), r"w_max .* must be in \(0, 100000\] or inf \(off\)"),
        ("rbf-ftsmc-pp", dict(s_max=1e5), r"s_max .* must be in \(0, 10000\] or inf \(off\)"),
        ("pd-gravity", dict(kp=1e9), r"kp .* must be in \[0, 100000\] \(Kp \[N·m/rad\]"),
        ("rbf-ftsmc-pp", dict(lam=math.nan), r"lam"),
        ("rbf-ftsmc-pp", dict(gamma1=1.0), r"gamma1 .* must be in \(1, 10\]"),
        ("rbf-ftsmc-pp", dict(gamma2=1.0), r"gamma2 .* must be in \(0, 1\)"),
        ("rbf-ftsmc-pp", dict(nu2=0.0), r"nu2"),
        ("rbf-ftsmc-pp", dict(mu=1.5), r"mu"),
        ("rbf-ftsmc-pp", dict(beta3=-1.0), r"beta3"),
        ("rbf-ftsmc-pp", dict(delta=0.0), r"delta"),
        ("rbf-ftsmc-pp", dict(phi0=0.001), r"phi0 > phif"),
        ("rbf-ftsmc-pp", dict(k=(1.0, 2.0, 3.0)), r"shape \(3,\); need a scalar or \(2,\)"),
        ("rbf-ftsmc-pp", dict(k="big"), r"not a number"),
        ("rbf-ftsmc-pp", dict(adaptation="fast"), r"one of 'paper', 'lyapunov'"),
        ("rbf-ftsmc-pp", dict(rbf_centres=2.5), r"integer"),
        ("rbf-ftsmc-pp", dict(beta4=math.inf), r"beta4"),
        ("nftsmc", dict(alpha2=2.0), r"alpha2 .* \(1, 2\)"),
        ("nftsmc", dict(alpha1=1.2), r"alpha1 > alpha2"),
        ("nftsmc", dict(ed_floor=0.0), r"ed_floor"),
        ("fxtsmc", dict(delta1=1.0), r"delta1"),
        ("fxtsmc", dict(delta2=0.9), r"delta2"),
        ("pd-gravity", dict(kp=-5.0), r"kp"),
        ("computed-torque", dict(friction="yes"), r"friction"),
    ],
)
def test_gain_validation(arm: plant.Robot, name: str, overrides: dict, match: str) -> None:
    with pytest.raises(InvalidGain, match=match):
        make_controller(name, arm, **overrides)


@pytest.mark.parametrize("name", sorted(GAIN_TYPES))
def test_every_gain_has_a_finite_range(name: str) -> None:
    """Issue 11: no gain is unbounded (``inf`` only as a documented "off" value)."""
    cls = GAIN_TYPES[name]
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        m = f.metadata
        assert m, f"{name}.{f.name} has no range"
        if m["choices"]:
            continue
        assert math.isfinite(m["lo"]) and math.isfinite(m["hi"]), f"{name}.{f.name}"
        assert m["doc"], f"{name}.{f.name} has no documented meaning"
        if m["off"] is None:
            with pytest.raises(InvalidGain, match=f.name):
                with_overrides(cls(), **{f.name: m["hi"] * 2 + 1})


def test_other_construction_errors(arm: plant.Robot, ets: plant.Robot) -> None:
    with pytest.raises(InvalidGain, match="unknown controller 'smc'"):
        make_controller("smc", arm)
    with pytest.raises(InvalidGain, match="only for rbf-ftsmc-pp"):
        make_controller("ftsmc", arm, rbf="weights.npz")
    with pytest.raises(InvalidGain, match="takes FtsmcGains"):
        make_controller("ftsmc", arm, gains=NftsmcGains())
    with pytest.raises(InvalidGain, match="n = 7 joints; robot"):
        make_controller("ftsmc", arm, gains=FtsmcGains())
    with pytest.raises(InvalidGain, match="no recorded default gains for n = 3"):
        default_gains("ftsmc", 3)
    # scalars broadcast, and the recorded 7-DoF gains are the paper's §4.2.2 set
    c = make_controller("rbf-ftsmc-pp", ets, beta4=0.1)
    g = c.gains  # type: ignore[attr-defined]
    assert g.beta4 == (0.1,) * 7
    assert g.k == (100, 100, 100, 150, 500, 400, 600)
    assert g.lam == (45, 45, 45, 35, 20, 20, 10)


# ------------------------------------------------------------------ the design property
def _fd_sdot(
    ctrl: Controller, robot: plant.Robot, t: float, q: Vec, qd: Vec, ref: RefSample, h: float = 1e-6
) -> tuple[Vec, Vec, Vec]:
    """``(s, ṡ by central differences along the closed loop, the law's τ)`` at one state."""
    cmd = ctrl.update(t, 1e-3, state(t, q, qd, 1), ref)
    s0 = ctrl.diag.s.copy()
    qdd = robot.forward_dynamics(q, qd, cmd.tau)
    out = []
    for sgn in (1.0, -1.0):
        dt = sgn * h
        r = RefSample(
            ref.q + dt * ref.qd + 0.5 * dt * dt * ref.qdd, ref.qd + dt * ref.qdd, ref.qdd.copy()
        )
        x = state(t + dt, q + dt * qd + 0.5 * dt * dt * qdd, qd + dt * qdd, 2)
        ctrl.update(t + dt, 1e-3, x, r)
        out.append(ctrl.diag.s.copy())
    return s0, (out[0] - out[1]) / (2 * h), cmd.tau


def _state_from_eps(
    eps: Vec, epsd: Vec, t: float, g: FtsmcGains, ref: RefSample, pp: bool
) -> tuple[Vec, Vec]:
    """The joint state whose (transformed) error is (ε, ε̇) at time t."""
    if not pp:
        return ref.q + eps, ref.qd + epsd
    phi, dphi, _ = Envelope(g.phi0, g.phif, g.alpha).at(t)
    e = inverse_transform(eps, phi, g.delta)
    r = transform(e, np.zeros_like(e), phi, dphi, g.delta).R
    ed = (epsd / r + dphi * e) / phi
    return ref.q + e, ref.qd + ed


@settings(max_examples=40, deadline=None)
@given(
    eps=st.lists(st.floats(-4.0, 4.0), min_size=2, max_size=2),
    frac=st.lists(st.floats(-0.5, 0.5), min_size=2, max_size=2),
    t=st.floats(0.01, 3.0),
    pp=st.booleans(),
)
def test_equivalent_control_gives_the_reaching_law(
    eps: list, frac: list, t: float, pp: bool
) -> None:
    """With the exact model, the law of eqs 23+26 (+ C q̇ + G) makes ``ṡ = −ρ(s)`` (eq 40).

    ṡ is measured by central differences along the true closed-loop motion (robot forward
    dynamics), so this checks ε̈, Ṙ, φ̈ and eq 24's terms together, inside the band and in
    the linear continuation beyond it. Samples where Remark 1's saturation is active (it
    deliberately approximates eq 24) or at a switching point are skipped.
    """
    arm = plant.load_robot("two-link-seed-consistent")
    name = "ftsmc-pp" if pp else "ftsmc"
    ctrl = make_controller(name, arm, mu=0.999)
    g = ctrl.gains  # type: ignore[attr-defined]
    e_arr = np.array(eps)
    assume(np.all(np.abs(e_arr) > 0.05) and np.all(np.abs(np.abs(e_arr) - 1.0) > 0.02))
    ext = math.atanh(1 - g.delta)
    assume(not pp or np.all(np.abs(np.abs(e_arr) - ext) > 0.02))  # the C¹ seam
    # ε̇ small enough that sat(|ε|^(γ2−1) ε̇, μ) is not active
    epsd = np.array(frac) * 0.999 * np.minimum(1.0, np.abs(e_arr) ** (1 - 0.6))
    ref = seed_ref(t)
    ctrl.reset(state(0.0, ref.q, ref.qd))
    q, qd = _state_from_eps(e_arr, epsd, t, g, ref, pp)
    s, sdot, _ = _fd_sdot(ctrl, arm, t, q, qd, ref)
    assume(np.all(np.abs(np.abs(s) - 1.0) > 1e-3) and np.all(np.abs(s) > 1e-3))
    expect = -reaching(
        s, np.array(g.beta1), np.array(g.beta2), np.array(g.beta3), np.array(g.nu1), np.array(g.nu2)
    )
    np.testing.assert_allclose(sdot, expect, rtol=1e-4, atol=1e-3)


def test_baseline_surfaces_follow_their_reaching_laws(arm: plant.Robot) -> None:
    """Eq 49: ``ṡ̄ = −K1 sig^.5 − K2 sig^1.5 − λ2α2|ė|^(α2−1) K3 sign``; eq 50 (θ̈d erratum
    fixed): ``ṡ = −K1 sig^.5 − K2 sig^1.5 − K3 s``. Away from the guarded singularities."""
    t = 0.7
    ref = seed_ref(t)
    q = ref.q + np.array([0.03, -0.02])
    qd = ref.qd + np.array([0.2, -0.15])
    c1 = make_controller("nftsmc", arm)
    c1.reset(state(0.0, ref.q, ref.qd))
    s, sdot, _ = _fd_sdot(c1, arm, t, q, qd, ref)
    g = c1.gains  # type: ignore[attr-defined]
    ed = qd - ref.qd
    l2, a2 = np.array(g.lam2), np.array(g.alpha2)
    expect = (
        -np.array(g.k1) * sig(s, 0.5)
        - np.array(g.k2) * sig(s, 1.5)
        - l2 * a2 * np.abs(ed) ** (a2 - 1) * np.array(g.k3) * np.sign(s)
    )
    np.testing.assert_allclose(sdot, expect, rtol=1e-4)
    c2 = make_controller("fxtsmc", arm)
    c2.reset(state(0.0, ref.q, ref.qd))
    s, sdot, _ = _fd_sdot(c2, arm, t, q, qd, ref)
    g = c2.gains  # type: ignore[attr-defined]
    expect = -np.array(g.k1) * sig(s, 0.5) - np.array(g.k2) * sig(s, 1.5) - np.array(g.k3) * s
    np.testing.assert_allclose(sdot, expect, rtol=1e-4)


def test_at_zero_error_the_law_is_feedforward(arm: plant.Robot, ets: plant.Robot) -> None:
    """e = ė = 0 ⇒ s = 0 and τ = D θ̈d + (C q̇ + G for the model-based laws; 0 for Ŵ = 0)."""
    for robot in (arm, ets):
        n = robot.n
        rng = np.random.default_rng(2)
        q = 0.5 * (robot.lower + robot.upper) + 0.1 * rng.standard_normal(n)
        qd = 0.2 * rng.standard_normal(n)
        ref = RefSample(q.copy(), qd.copy(), rng.standard_normal(n))
        dq = robot.mass_matrix(q) @ ref.qdd
        model = robot.coriolis(q, qd) + robot.gravity(q)
        expect = {
            "rbf-ftsmc-pp": dq,
            "ftsmc-pp": dq + model,
            "ftsmc": dq + model,
            "nftsmc": dq + model,
            "fxtsmc": dq + model,
            "pd-gravity": robot.gravity(q),
            "computed-torque": dq + model + robot.friction(qd),
        }
        for name, tau in expect.items():
            c = make_controller(name, robot)
            c.reset(state(0.0, q, qd))
            cmd = c.update(0.5, 1e-3, state(0.5, q, qd, 1), ref)
            np.testing.assert_allclose(cmd.tau, tau, atol=1e-9, err_msg=name)
            np.testing.assert_allclose(c.diag.s, 0.0, atol=1e-12)
            d = c.diag
            np.testing.assert_allclose(d.tau_eq + d.tau_rl + d.tau_nn, cmd.tau, atol=1e-12)


# ------------------------------------------------------------------ closed loop
def test_proposed_law_keeps_the_error_in_the_band(arm: plant.Robot) -> None:
    """rbf-ftsmc-pp on the seed's arm (exact D, no disturbance, ideal sensors), eqs 51-52,
    started inside the band: |e| < φ(t) at every sample, for the cold-started network and
    for the offline-fitted one."""
    ref0 = seed_ref(0.0)
    q0 = ref0.q + np.array([0.03, -0.03])  # 0.3 φ0
    nets = [None, pretrained_rbf(arm, samples=4000)[0]]
    for net in nets:
        c = make_controller("rbf-ftsmc-pp", arm, rbf=net)
        log = run(c, arm, seed_ref, q0, 5.0)
        ratio = np.abs(log["e"]) / log["phi"]
        assert ratio.max() < 1.0
        assert not log["viol"].any() and c.diag.violations.sum() == 0
        assert np.abs(log["e"][-500:]).max() < 0.2 * 0.01  # settled well inside φf
        assert np.all(np.isfinite(log["tau"]))
        assert np.abs(c.rbf.weights).max() > 0  # type: ignore[attr-defined]


DISTURBANCES = {
    "step": Step(0.2, (20.0, 8.0)),
    "pulse": Pulse(0.2, 0.05, (80.0, -40.0)),
    "push": Push(0.2, 0.3, (60.0, 30.0), ramp=0.05),
    "nan": NaNSensor(0.2, 0.03, (0, 1)),
    "nan-one-joint": NaNSensor(0.2, 0.2, (1,)),
    "stale": StaleSensor(0.2, 0.05),
}


@pytest.mark.parametrize("dist", sorted(DISTURBANCES))
@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_no_nan_under_any_scripted_disturbance(arm: plant.Robot, name: str, dist: str) -> None:
    """Every command stays finite; NaN samples are flagged and get the held/zero command."""
    c = make_controller(name, arm)
    d = DISTURBANCES[dist]
    log = run(c, arm, seed_ref, seed_ref(0.0).q + np.array([0.02, -0.02]), 0.6, disturbances=(d,))
    assert np.all(np.isfinite(log["tau"]))
    if isinstance(d, NaNSensor):
        k0 = round(d.t0 / 1e-3)
        k1 = round((d.t0 + d.duration) / 1e-3)
        assert log["in_fault"][k0:k1].all() and not log["in_fault"][:k0].any()
        assert not log["in_fault"][k1 + 1 :].any()
        held = round(c.gains.nan_hold_s / 1e-3)  # type: ignore[attr-defined]
        for k in range(k0, k1):  # the last finite command, held, then zero
            want = log["tau"][k0 - 1] if k - k0 < held else np.zeros(2)
            np.testing.assert_allclose(log["tau"][k], want, atol=1e-12)
        assert c.diag.n_input_faults == k1 - k0
    if isinstance(d, StaleSensor):
        assert log["stale"].sum() == c.diag.n_stale > 0


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_ets_marse_disturbances_stay_finite(ets: plant.Robot, name: str) -> None:
    q0 = np.deg2rad([30, 60, 0, 60, 0, -5, 0])
    ref = RefSample(q0, np.zeros(7), np.zeros(7))
    dists = (
        Push(0.1, 0.2, (5.0, 15.0, 3.0, 5.0, 1.0, 1.0, 1.0)),
        Step(0.3, (0, 0, 0, 0, 2, 2, 2)),
        NaNSensor(0.35, 0.01, (3,)),
        StaleSensor(0.4, 0.02),
    )
    c = make_controller(name, ets)
    log = run(c, ets, lambda _t: ref, q0, 0.5, cfg=SimConfig(), disturbances=dists)
    assert np.all(np.isfinite(log["tau"]))
    assert log["in_fault"].sum() == 10 and log["stale"].sum() > 0


def test_band_violation_is_counted_not_nan(arm: plant.Robot) -> None:
    """A sample far outside the band: flagged, counted, timed, and a finite command."""
    c = make_controller("rbf-ftsmc-pp", arm)
    ref = seed_ref(1.0)
    c.reset(state(0.0, ref.q, ref.qd))
    phi = float(Envelope((0.1,), (0.01,), (2.0,)).at(1.0)[0][0])
    for k in range(5):
        cmd = c.update(
            1.0 + k * 1e-3,
            1e-3,
            state(1.0, ref.q + np.array([3 * phi, 0.0]), ref.qd + 5.0, k + 1),
            ref,
        )
        assert np.all(np.isfinite(cmd.tau))
    d = c.diag
    assert d.violation.tolist() == [True, False] and d.any_violation
    assert d.violations.tolist() == [5, 0]
    assert d.violation_run_s[0] == pytest.approx(5e-3)
    c.update(1.006, 1e-3, state(1.0, ref.q, ref.qd, 9), ref)
    assert d.violations.tolist() == [5, 0] and d.violation_run_s[0] == 0.0
    # a push the law cannot hold inside the band: counted, finite, recovers
    c = make_controller("rbf-ftsmc-pp", arm)
    log = run(
        c,
        arm,
        seed_ref,
        seed_ref(0.0).q,
        2.0,
        disturbances=(Push(1.0, 0.4, (-150.0, 60.0), ramp=0.02),),
    )
    assert c.diag.violations.sum() > 0 and log["viol"].any()
    assert np.all(np.isfinite(log["tau"]))
    assert not log["viol"][-200:].any()  # back inside once the push ends
    c.reset(state(0.0, ref.q, ref.qd))
    assert c.diag.violations.sum() == 0 and c.diag.n_updates == 0


def test_reset_restores_the_initial_weights(arm: plant.Robot) -> None:
    net, _ = pretrained_rbf(arm, samples=2000)
    w0 = net.weights.copy()
    c = make_controller("rbf-ftsmc-pp", arm, rbf=net)
    run(c, arm, seed_ref, seed_ref(0.0).q + 0.02, 0.3)
    assert not np.allclose(net.weights, w0)
    c.reset(state(0.0, seed_ref(0.0).q, np.zeros(2)))
    np.testing.assert_array_equal(net.weights, w0)


def test_without_the_transform_eps_is_e(arm: plant.Robot) -> None:
    c = make_controller("ftsmc", arm)
    ref = seed_ref(0.5)
    c.reset(state(0.0, ref.q, ref.qd))
    c.update(0.5, 1e-3, state(0.5, ref.q + 0.03, ref.qd, 1), ref)
    np.testing.assert_allclose(c.diag.eps, c.diag.e)
    c = make_controller("ftsmc-pp", arm)
    c.reset(state(0.0, ref.q, ref.qd))
    c.update(0.5, 1e-3, state(0.5, ref.q + 0.03, ref.qd, 1), ref)
    phi = c.diag.phi
    np.testing.assert_allclose(c.diag.eps, np.arctanh(0.03 / phi))


@pytest.mark.parametrize("patient", [False, True])
def test_proposed_law_on_ets_marse_stays_in_the_band(ets: plant.Robot, patient: bool) -> None:
    """The 7-DoF law with the paper's §4.2.2 gains, cold-started RBF, on a smooth reach
    (1 − cos, 4 s period, 20-25° per joint) from rest: inside the band throughout; with
    the patient's arm as the unmodelled load and the realistic sensors too."""
    q_mid = np.deg2rad([30, 60, 0, 60, 0, -5, 0])
    amp = np.deg2rad([20, 20, 20, 25, 20, 10, 15])
    w = 2 * np.pi / 4

    def ref(t: float) -> RefSample:
        s, c = math.sin(w * t), math.cos(w * t)
        return RefSample(q_mid + amp * (1 - c) / 2, amp * w * s / 2, amp * w * w * c / 2)

    c = make_controller("rbf-ftsmc-pp", ets)
    cfg = SimConfig() if patient else SimConfig.ideal()
    p = SimulatedPlant(
        ets, cfg, patient=plant.PatientProfile(1.75, 75) if patient else None, q0=q_mid
    )
    p.configure()
    p.activate()
    s = p.read()
    c.reset(s)
    worst = np.zeros(7)
    for _ in range(4000):
        cmd = c.update(s.t, p.dt, s, ref(s.t))
        assert np.all(np.isfinite(cmd.tau))
        worst = np.maximum(worst, np.abs(c.diag.e) / c.diag.phi)
        p.write(cmd)
        s = p.read()
    assert c.diag.violations.sum() == 0
    assert worst.max() < 0.8


@pytest.mark.parametrize("law", ["paper", "lyapunov"])
def test_adaptation_inside_the_controller_is_eq_44(arm: plant.Robot, law: str) -> None:
    """One update moves Ŵ by ``dt φ(X) uᵀ Γ``: ``u = s`` ("paper", eq 44) or
    ``u = D⁻¹ΦR s`` ("lyapunov"), with ``Γ = β4`` literally (``rate_normalise=False``)."""
    c = make_controller("rbf-ftsmc-pp", arm, adaptation=law, beta4=(0.5, 0.2), rate_normalise=False)
    net = c.rbf  # type: ignore[attr-defined]
    ref = seed_ref(0.4)
    c.reset(state(0.0, ref.q, ref.qd))
    q, qd = ref.q + np.array([0.01, -0.02]), ref.qd + np.array([0.1, 0.05])
    w0 = net.weights.copy()
    phi_x = net.features(q, qd)
    c.update(0.4, 2e-3, state(0.4, q, qd, 1), ref)
    s = c.diag.s.copy()
    if law == "paper":
        u = s
    else:
        g = c.gains  # type: ignore[attr-defined]
        phi, dphi, _ = Envelope(g.phi0, g.phif, g.alpha).at(0.4)
        b = 1.0 / transform(q - ref.q, qd - ref.qd, phi, dphi, g.delta).gain_inv
        u = np.linalg.solve(arm.mass_matrix(q), b * s)
    np.testing.assert_allclose(
        net.weights - w0, 2e-3 * np.outer(phi_x, np.array([0.5, 0.2]) * u), rtol=1e-9, atol=1e-15
    )


def test_the_kernels_linear_solve_matches_numpy_and_leaves_its_inputs_alone() -> None:
    """``control._law._solve`` (Gaussian elimination with partial pivoting, in the
    workspace's scratch rows): equal to ``numpy.linalg.solve`` on random well-posed
    systems (including ones that need pivoting), ``a`` and ``b`` untouched, False on a
    singular matrix."""
    from control import _law as L

    rng = np.random.default_rng(7)
    for n in (1, 2, 7):
        for _ in range(20):
            a = rng.normal(size=(n, n)) + (0.0 if n > 1 else 1.0)
            a[0, 0] = 0.0 if n > 1 else a[0, 0]  # the first pivot needs a row swap
            b = rng.normal(size=n)
            a0, b0 = a.copy(), b.copy()
            w = np.full((L.workspace_rows(n), n), np.nan)
            out = np.zeros(n)
            assert L._solve(a, b, out, w)
            np.testing.assert_allclose(out, np.linalg.solve(a0, b0), rtol=1e-9, atol=1e-12)
            assert np.array_equal(a, a0) and np.array_equal(b, b0)
    w = np.zeros((L.workspace_rows(2), 2))
    assert not L._solve(np.array([[1.0, 2.0], [2.0, 4.0]]), np.ones(2), np.zeros(2), w)
