"""The switching surface (eqs 10-13), its rate (eqs 24-25), sig^p and the reaching law (26-28)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.reaching import reaching
from control.surface import sig, surface, surface_rate, surface_terms

gains = dict(
    k=st.floats(0.1, 600.0),
    lam=st.floats(0.1, 100.0),
    g1=st.floats(1.01, 3.0),
    g2=st.floats(0.05, 0.99),
)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-1e6, 1e6), p=st.floats(0.0, 3.0))
def test_sig_definition(x: float, p: float) -> None:
    """``sig^p(x) = |x|^p sign(x)``, odd, with ``sig^p(0) = 0`` (eq 13)."""
    v = float(sig(x, p))
    assert v == pytest.approx(math.copysign(abs(x) ** p, x) if x != 0 else 0.0, rel=1e-12)
    assert float(sig(-x, p)) == -v
    assert float(sig(x, 1.0)) == x
    assert sig(np.array([-2.0, 0.0, 3.0]), 2.0).tolist() == [-4.0, 0.0, 9.0]


@settings(max_examples=200, deadline=None)
@given(**gains, side=st.sampled_from([-1.0, 1.0]))
def test_surface_continuous_at_unit_eps(
    k: float, lam: float, g1: float, g2: float, side: float
) -> None:
    """The piecewise exponents switch at |ε| = 1 without a jump (``1^p = 1``)."""
    h = 1e-9
    inner = float(surface_terms(side * (1.0 - h), k, lam, g1, g2))
    outer = float(surface_terms(side * (1.0 + h), k, lam, g1, g2))
    at = float(surface_terms(side * 1.0, k, lam, g1, g2))
    assert at == pytest.approx(side * (k + lam), rel=1e-12)
    assert inner == pytest.approx(at, rel=1e-7)
    assert outer == pytest.approx(at, rel=1e-7)


def test_piecewise_exponents_of_eqs_11_12() -> None:
    """|ε| > 1: γ1 = γ1*, γ2 = 1; |ε| ≤ 1: γ1 = 1, γ2 = γ2* (the eq 12 erratum: γ2*)."""
    k, lam, g1, g2 = 3.0, 5.0, 1.5, 0.5
    assert float(surface_terms(4.0, k, lam, g1, g2)) == pytest.approx(k * 8.0 + lam * 4.0)
    assert float(surface_terms(0.25, k, lam, g1, g2)) == pytest.approx(k * 0.25 + lam * 0.5)
    assert float(surface(0.25, 2.0, k, lam, g1, g2)) == pytest.approx(2.0 + k * 0.25 + lam * 0.5)


@settings(max_examples=200, deadline=None)
@given(**gains, eps=st.floats(-5.0, 5.0), epsd=st.floats(-3.0, 3.0))
def test_surface_rate_is_the_time_derivative(
    k: float, lam: float, g1: float, g2: float, eps: float, epsd: float
) -> None:
    """Without saturation (μ = ∞), eq 24's terms are ``d/dt [K sig^γ1(ε) + Λ sig^γ2(ε)]``."""
    if abs(abs(eps) - 1.0) < 1e-3 or abs(eps) < 1e-3:
        return  # not differentiable at the switch / singular rate at 0
    h = 1e-6 * abs(eps)
    slope = (
        float(surface_terms(eps + h, k, lam, g1, g2))
        - float(surface_terms(eps - h, k, lam, g1, g2))
    ) / (2 * h)
    rate = float(surface_rate(eps, epsd, k, lam, g1, g2, math.inf))
    assert rate == pytest.approx(slope * epsd, rel=1e-6, abs=1e-300)


def test_surface_rate_saturation_of_remark_1() -> None:
    """``sat(|ε|^(γ2−1) ε̇, μ)`` bounds the singular term as ε → 0 (eq 25), never NaN."""
    k, lam, g1, g2, mu = 10.0, 5.0, 1.2, 0.6, 0.3
    for eps in (1e-300, 1e-12, 0.0, -0.0):
        r = float(surface_rate(eps, 2.0, k, lam, g1, g2, mu))
        assert math.isfinite(r)
        assert r == pytest.approx(k * 2.0 + lam * g2 * mu)
    assert float(surface_rate(0.0, 0.0, k, lam, g1, g2, mu)) == 0.0
    assert float(surface_rate(0.0, -1.0, k, lam, g1, g2, mu)) == pytest.approx(-k - lam * g2 * mu)


@settings(max_examples=100, deadline=None)
@given(
    s=st.floats(-1e4, 1e4),
    b1=st.floats(0.1, 10),
    b2=st.floats(0.1, 10),
    b3=st.floats(0, 10),
    n1=st.floats(1.01, 3.0),
    n2=st.floats(0.05, 0.99),
)
def test_reaching_law_of_eqs_26_28(
    s: float, b1: float, b2: float, b3: float, n1: float, n2: float
) -> None:
    """ρ(s) = β1 sig^ν1 + β2 sig^ν2 + β3 sign, exponents switching at |s| = 1; odd, continuous."""
    r = float(reaching(s, b1, b2, b3, n1, n2))
    a = abs(s)
    sg = (s > 0) - (s < 0)
    e1, e2 = (n1, 1.0) if a > 1 else (1.0, n2)
    assert r == pytest.approx(sg * (b1 * a**e1 + b2 * a**e2 + b3), rel=1e-12, abs=1e-300)
    assert float(reaching(-s, b1, b2, b3, n1, n2)) == -r
    lo = float(reaching(1 - 1e-10, b1, b2, b3, n1, n2))
    hi = float(reaching(1 + 1e-10, b1, b2, b3, n1, n2))
    assert lo == pytest.approx(hi, rel=1e-8)
