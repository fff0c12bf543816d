"""Prescribed performance: envelope (eq 4) and error transform (eqs 6-9), incl. the band edge."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.base import InvalidGain
from control.performance import DEFAULT_DELTA, Envelope, inverse_transform, transform

finite = st.floats(allow_nan=False, allow_infinity=False)
phis = st.floats(1e-3, 1.0)


def _eps(e: float, phi: float, delta: float = DEFAULT_DELTA) -> float:
    return float(transform([e], [0.0], [phi], [0.0], delta).eps[0])


@settings(max_examples=300, deadline=None)
@given(r=st.floats(-0.999, 0.999), phi=phis, delta=st.floats(1e-4, 0.5))
def test_round_trip_e_eps_e(r: float, phi: float, delta: float) -> None:
    """e → ε (eq 8, with its continuation) → e (eqs 6-7) is the identity."""
    e = r * phi
    eps = _eps(e, phi, delta)
    back = float(inverse_transform(eps, phi, delta))
    assert back == pytest.approx(e, rel=1e-9, abs=1e-12 * phi)


@settings(max_examples=200, deadline=None)
@given(r=st.floats(-0.9, 0.9), phi=phis)
def test_inside_the_band_it_is_eq_8(r: float, phi: float) -> None:
    """Inside ``1 − δ``: ``ε = ½[ln(φ + e) − ln(φ − e)]`` exactly, and ``e = φ tanh ε``."""
    e = r * phi
    eps = _eps(e, phi)
    assert eps == pytest.approx(0.5 * (math.log(phi + e) - math.log(phi - e)), abs=1e-12)
    assert phi * math.tanh(eps) == pytest.approx(e, abs=1e-13)


def _path(t: float, c: tuple[float, ...], env: Envelope) -> tuple[float, float, float, float]:
    """A smooth error path e(t) = r(t) φ(t) and its derivative, for one joint."""
    a, b, w = c
    phi, dphi, _ = (x[0] for x in env.at(t))
    r = a + b * math.sin(w * t)
    dr = b * w * math.cos(w * t)
    return r * phi, dr * phi + r * dphi, phi, dphi


@settings(max_examples=150, deadline=None)
@given(
    a=st.floats(-1.6, 1.6),
    b=st.floats(-0.3, 0.3),
    w=st.floats(0.1, 5.0),
    t=st.floats(1e-3, 3.0),
    alpha=st.floats(0.5, 4.0),
)
def test_eps_dot_and_r_dot_match_finite_differences(
    a: float, b: float, w: float, t: float, alpha: float
) -> None:
    """ε̇ (eq 9) and Ṙ against central differences along a path, on both sides of the edge."""
    env = Envelope((0.1,), (0.01,), (alpha,))
    h = 1e-6

    def at(tt: float) -> tuple[float, float, float]:
        e, ed, phi, dphi = _path(tt, (a, b, w), env)
        tr = transform([e], [ed], [phi], [dphi])
        return float(tr.eps[0]), float(tr.eps_dot[0]), float(tr.R[0])

    e0, _, phi0, _ = _path(t, (a, b, w), env)
    edge = abs(abs(e0 / phi0) - (1 - DEFAULT_DELTA))
    if edge < 1e-3:  # the continuation is C¹ only: skip samples right at the seam
        return
    eps_p, _, r_p = at(t + h)
    eps_m, _, r_m = at(t - h)
    _, epsd, _ = at(t)
    e, ed, phi, dphi = _path(t, (a, b, w), env)
    rd = float(transform([e], [ed], [phi], [dphi]).R_dot[0])
    scale = 1.0 + abs(epsd)
    assert (eps_p - eps_m) / (2 * h) == pytest.approx(epsd, abs=1e-5 * scale, rel=1e-5)
    assert (r_p - r_m) / (2 * h) == pytest.approx(rd, rel=1e-4, abs=1e-4 * (1 + abs(rd)))


def test_envelope_derivatives_match_finite_differences() -> None:
    env = Envelope((0.1, 0.3), (0.01, 0.02), (2.0, 0.5))
    t, h = 0.7, 1e-6
    _, dp, ddp = env.at(t)
    pp, dpp, _ = env.at(t + h)
    pm, dpm, _ = env.at(t - h)
    np.testing.assert_allclose((pp - pm) / (2 * h), dp, rtol=1e-7)
    np.testing.assert_allclose((dpp - dpm) / (2 * h), ddp, rtol=1e-6)
    np.testing.assert_allclose(env.at(0.0)[0], [0.1, 0.3])
    np.testing.assert_allclose(env.at(1e3)[0], [0.01, 0.02])
    assert env.at(np.array([0.0, 1.0]))[0].shape == (2, 2)


@settings(max_examples=300, deadline=None)
@given(
    e=finite,
    ed=finite,
    phi=st.floats(1e-6, 10.0),
    dphi=st.floats(-100.0, 0.0),
    delta=st.floats(1e-6, 0.99),
)
def test_never_nan_or_inf(e: float, ed: float, phi: float, dphi: float, delta: float) -> None:
    """Any finite sample, in or far out of the band, gives a finite transform."""
    if abs(e) > 1e150 or abs(ed) > 1e150:  # products must stay representable
        return
    tr = transform([e], [ed], [phi], [dphi], delta)
    for v in (tr.eps, tr.eps_dot, tr.R, tr.R_dot, tr.gain_inv):
        assert np.all(np.isfinite(v))
    assert bool(tr.violation[0]) == (abs(e) >= phi)
    assert tr.gain_inv[0] >= phi * delta * (2 - delta) * (1 - 1e-12)


def test_band_violation_is_flagged_and_authority_kept() -> None:
    """|e| ≥ φ is a violation; beyond ``1 − δ`` the authority Φ⁻¹R⁻¹ stays at φδ(2−δ)."""
    phi = 0.01
    e = np.array([0.0, 0.5, 0.96, 1.0, 3.0, -50.0]) * phi
    tr = transform(e, np.zeros(6), np.full(6, phi), np.zeros(6))
    assert tr.violation.tolist() == [False, False, False, True, True, True]
    assert tr.extended.tolist() == [False, False, True, True, True, True]
    floor = phi * DEFAULT_DELTA * (2 - DEFAULT_DELTA)
    np.testing.assert_allclose(tr.gain_inv[2:], floor)
    assert tr.gain_inv[0] == pytest.approx(phi)
    # ε keeps growing outside (no frozen clip), so the law keeps seeing the error
    assert tr.eps[4] > tr.eps[3] > tr.eps[2] > tr.eps[1] > 0 > tr.eps[5]


def test_continuation_is_c1_at_the_seam() -> None:
    phi, d = 0.02, DEFAULT_DELTA
    rc = 1 - d
    lo, hi = (rc - 1e-9) * phi, (rc + 1e-9) * phi
    tr = transform([lo, hi], [0.3, 0.3], [phi, phi], [-0.1, -0.1])
    assert tr.eps[0] == pytest.approx(tr.eps[1], abs=1e-6)
    assert tr.eps_dot[0] == pytest.approx(tr.eps_dot[1], rel=1e-6)
    assert tr.R[0] == pytest.approx(tr.R[1], rel=1e-6)


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, math.nan])
def test_invalid_delta(bad: float) -> None:
    with pytest.raises(InvalidGain, match="delta"):
        transform([0.0], [0.0], [0.1], [0.0], bad)


@pytest.mark.parametrize(
    ("phi0", "phif", "alpha", "match"),
    [
        ((0.1,), (0.2,), (1.0,), "phi0"),
        ((0.1,), (0.0,), (1.0,), "phif"),
        ((0.1,), (0.01,), (-1.0,), "alpha"),
        ((math.nan,), (0.01,), (1.0,), "finite"),
    ],
)
def test_envelope_validation(phi0: tuple, phif: tuple, alpha: tuple, match: str) -> None:
    with pytest.raises(InvalidGain, match=match):
        Envelope(phi0, phif, alpha)
