"""The hardened proposed law (control.gains.HARDENED): each switch does what it says and
nothing else, and together they keep the law bounded where the paper's law is not."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import plant
from control.base import RefSample
from control.controllers import CompositeController, LawStructure, make_controller
from control.gains import HARDENED, default_gains, with_overrides
from plant import JointState

NO_COMP = LawStructure(transform=True, compensator="none")  # τ depends on q̇ only via ė


@pytest.fixture(scope="module")
def arm() -> plant.Robot:
    return plant.load_robot("two-link-seed-consistent")


def ref(t: float) -> RefSample:
    return RefSample(np.array([0.6 + 0.1 * t, 1.4]), np.array([0.1, 0.0]), np.zeros(2))


def samples(k: int, seed: int = 0) -> list[JointState]:
    """k samples near the reference with a noisy, jumping velocity (inside the band)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(k):
        t = i * 1e-3
        r = ref(t)
        q = r.q + rng.uniform(-0.02, 0.02, 2)
        qd = r.qd + rng.normal(0.0, 0.5, 2) + (1.0 if i > k // 2 else 0.0)
        out.append(JointState(t, q, qd, np.zeros(2), np.zeros(3), i))
    return out


def test_the_velocity_filter_is_a_first_order_low_pass_on_the_error_rate(arm) -> None:
    """With ed_filter_hz = f the law's torque equals the unfiltered law's fed the
    low-passed ė (a = 1 − exp(−2π f dt), started at the first sample), sample by sample."""
    hz = 25.0
    base = default_gains("ftsmc-pp", 2)
    filt = CompositeController("f", arm, with_overrides(base, ed_filter_hz=hz), NO_COMP)
    plain = CompositeController("p", arm, base, NO_COMP)
    seq = samples(200)
    filt.reset(seq[0])
    plain.reset(seq[0])
    a = 1.0 - math.exp(-2.0 * math.pi * hz * 1e-3)
    edf = None
    for s in seq:
        r = ref(s.t)
        ed = s.qd - r.qd
        edf = ed.copy() if edf is None else edf + a * (ed - edf)
        fed = dataclasses.replace(s, qd=r.qd + edf)
        np.testing.assert_allclose(
            filt.update(s.t, 1e-3, s, r).tau, plain.update(s.t, 1e-3, fed, r).tau, rtol=1e-12
        )
    # and it filters: the raw law's torque moves more from sample to sample
    filt.reset(seq[0])
    plain.reset(seq[0])
    tf = np.array([filt.update(s.t, 1e-3, s, ref(s.t)).tau for s in seq])
    tp = np.array([plain.update(s.t, 1e-3, s, ref(s.t)).tau for s in seq])
    assert np.abs(np.diff(tf, axis=0)).sum() < 0.5 * np.abs(np.diff(tp, axis=0)).sum()


def test_the_command_saturates_inside_the_law_and_the_adaptation_holds_still(arm) -> None:
    """tau_max: |τ| ≤ tau_max; on a step where the law's own sum exceeds it on any joint
    Ŵ holds still (no wind-up), on the others it adapts as before."""
    g = with_overrides(default_gains("rbf-ftsmc-pp", 2), tau_max=500.0)
    capped = make_controller("rbf-ftsmc-pp", arm, gains=g)
    assert isinstance(capped, CompositeController) and capped.rbf is not None
    seq = samples(300, seed=1)
    capped.reset(seq[0])
    held = moved = 0
    for s in seq:
        before = capped.rbf.weights.copy()
        tau = capped.update(s.t, 1e-3, s, ref(s.t)).tau
        d = capped.diag
        assert np.all(np.abs(tau) <= 500.0)
        if np.any(np.abs(d.tau_eq + d.tau_rl + d.tau_nn) > 500.0):
            assert np.array_equal(capped.rbf.weights, before)
            np.testing.assert_array_equal(np.abs(tau).max(), 500.0)
            held += 1
        else:
            assert not np.array_equal(capped.rbf.weights, before)
            moved += 1
    assert held > 0 and moved > 0, (held, moved)  # both cases were exercised


def test_the_switches_are_off_in_the_papers_law() -> None:
    g = default_gains("rbf-ftsmc-pp", 7)
    assert math.isinf(g.ed_filter_hz) and all(math.isinf(x) for x in g.tau_max)  # type: ignore[attr-defined]
    h = default_gains("rbf-ftsmc-pp-hardened", 7)
    assert h == with_overrides(g, **HARDENED)
    for n in (2, 7):
        hh = default_gains("rbf-ftsmc-pp-hardened", n)
        assert hh.beta4 == (0.03,) * n and hh.ed_filter_hz == 25.0  # type: ignore[attr-defined]


def test_with_5_ms_of_actuator_lag_the_hardened_law_stays_in_its_band() -> None:
    """seed-7dof (the ETS-MARSE with the patient's arm) with a 5 ms first-order actuator
    lag: the paper's law leaves its band and the torque runs away; the hardened one
    stays bounded, inside the band, the handle within 1.5 cm (issue 12's target)."""
    from app.studies import SCENARIOS, run_controller

    scn = SCENARIOS["seed-7dof"]
    lagged = dataclasses.replace(scn, sim=dataclasses.replace(scn.sim, lag_s=0.005))
    paper = run_controller(lagged, "rbf-ftsmc-pp").metrics
    hard = run_controller(lagged, "rbf-ftsmc-pp-hardened").metrics
    assert paper["band_violations"] > 0 and max(paper["max_abs_torque"]) > 1e3
    assert hard["finite"] and hard["band_violations"] == 0
    assert hard["cartesian_error_max_m"] < 0.015
    assert max(hard["max_abs_torque"]) <= 40.0


def test_the_wide_band_edge_is_the_papers_law_inside_and_a_bounded_gain_outside(arm) -> None:
    """``delta``: with |e/φ| < 1 − δ on every joint the torque is the paper's (δ = 0.05)
    to the bit; beyond it the transform is continued linearly, so the authority
    Φ⁻¹R⁻¹ = 1/(φ R) the law applies stays at φκ, κ = δ(2 − δ), where the paper's law's
    falls towards 0.0975 φ — a smaller gain on the error near the edge."""
    from control.performance import transform

    paper = default_gains("ftsmc-pp", 2)
    wide = with_overrides(paper, delta=0.5)
    a = CompositeController("paper", arm, paper, NO_COMP)
    b = CompositeController("wide", arm, wide, NO_COMP)
    t = 3.0  # φ ≈ φf
    r = ref(t)
    at_ref = JointState(t, r.q, r.qd, np.zeros(2), np.zeros(3), 0)
    a.reset(at_ref)
    a.update(t, 1e-3, at_ref, r)
    phi = float(np.min(a.diag.phi))  # the narrower joint's band [rad]
    for frac, same in ((0.0, True), (0.3, True), (0.49, True), (0.7, False), (0.9, False)):
        s = JointState(t, r.q + frac * phi, r.qd, np.zeros(2), np.zeros(3), 1)
        a.reset(s)
        b.reset(s)
        ta, tb = a.update(t, 1e-3, s, r).tau, b.update(t, 1e-3, s, r).tau
        assert np.array_equal(ta, tb) == same, (frac, ta, tb)
    # the authority at 0.9 φ: φκ with δ = 0.5, vs φ(1 − 0.81) for the paper's transform
    e = np.array([0.9 * phi])
    tw = transform(e, np.zeros(1), np.array([phi]), np.zeros(1), 0.5)
    tp = transform(e, np.zeros(1), np.array([phi]), np.zeros(1), 0.05)
    assert 1.0 / (phi * float(tw.R[0])) == pytest.approx(phi * 0.75, rel=1e-12)
    assert 1.0 / (phi * float(tp.R[0])) == pytest.approx(phi * (1 - 0.81), rel=1e-12)
