"""Fixed-time bounds: the ideal sliding phase never exceeds T2 (eq 14/21), reaching T1 (eq 39).

The ideal dynamics are integrated in log coordinates, ``y = ln|x|``:
``ẏ = f(x)/x`` is smooth and well scaled over 1e-6 … 1e6, so scipy's ``solve_ivp`` with
tight tolerances resolves the time to reach ``|x| = tol`` accurately. The right-hand
sides are the project's own (``sliding_rhs``, ``reaching_rhs``), so the test checks the
piecewise exponents and the bound together.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from control.bounds import reaching_time_bound, settling_time_bound, sliding_time_bound
from control.reaching import reaching_rhs
from control.surface import sliding_rhs

TOL = 1e-6


def _time_to_tol(rhs, x0: float) -> float:  # type: ignore[no-untyped-def]
    """Time for ``ẋ = rhs(x)`` from x0 > 0 to reach ``x = TOL`` (log coordinates)."""

    def f(_t: float, y: np.ndarray) -> list[float]:
        x = math.exp(min(max(y[0], -700.0), 50.0))  # trial steps may overshoot
        return [rhs(x) / x]

    def hit(_t: float, y: np.ndarray) -> float:
        return y[0] - math.log(TOL)

    hit.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(
        f, (0.0, 1e3), [math.log(x0)], events=hit, rtol=1e-10, atol=1e-12, method="DOP853"
    )
    assert sol.t_events[0].size == 1, "never reached the tolerance"
    return float(sol.t_events[0][0])


x0s = st.floats(-3.0, 6.0).map(lambda u: 10.0**u)  # 1e-3 … 1e6, log-uniform


@settings(max_examples=60, deadline=None)
@given(
    x0=x0s,
    k=st.floats(1.0, 600.0),
    lam=st.floats(1.0, 100.0),
    g1=st.floats(1.05, 2.5),
    g2=st.floats(0.1, 0.95),
)
def test_sliding_phase_never_exceeds_t2(
    x0: float, k: float, lam: float, g1: float, g2: float
) -> None:
    """ε̇ = −K sig^γ1(ε) − Λ sig^γ2(ε) (eq 16) reaches |ε| < 1e-6 within T2, any ε(0)."""
    t = _time_to_tol(lambda x: float(sliding_rhs(x, k, lam, g1, g2)), x0)
    t2 = float(sliding_time_bound(k, lam, g1, g2))
    assert t <= t2 * (1 + 1e-7)


@settings(max_examples=60, deadline=None)
@given(
    x0=x0s,
    b1=st.floats(0.2, 20.0),
    b2=st.floats(0.2, 20.0),
    n1=st.floats(1.05, 2.5),
    n2=st.floats(0.1, 0.95),
)
def test_reaching_phase_never_exceeds_t1(
    x0: float, b1: float, b2: float, n1: float, n2: float
) -> None:
    """ṡ = −β1 sig^ν1(s) − β2 sig^ν2(s) (Theorem 2, β3 = 0) reaches |s| < 1e-6 within T1."""
    t = _time_to_tol(lambda x: float(reaching_rhs(x, b1, b2, n1, n2)), x0)
    t1 = float(reaching_time_bound(b1, b2, n1, n2))
    assert t <= t1 * (1 + 1e-7)


def test_bounds_are_tight_from_far_away() -> None:
    """From |ε(0)| = 1e6 the time is within a few % of T2 (the bound is exact at ∞).

    So a bound that is merely large would fail here.
    """
    k, lam, g1, g2 = 100.0, 45.0, 1.2, 0.6  # the paper's joint-1 gains
    t = _time_to_tol(lambda x: float(sliding_rhs(x, k, lam, g1, g2)), 1e6)
    t2 = float(sliding_time_bound(k, lam, g1, g2))
    # what is missing: ∞ → 1e6 (≤ 1e6^(1−γ1)/(k(γ1−1))) and 1e-6 → 0 (≤ tol^(1−γ2)/(λ(1−γ2)))
    missing = 1e6 ** (1 - g1) / (k * (g1 - 1)) + TOL ** (1 - g2) / (lam * (1 - g2))
    assert t2 - missing <= t <= t2
    b1, b2, n1, n2 = 1.0, 1.0, 1.7, 0.7  # the paper's β1, β2, ν1*, ν2*
    t = _time_to_tol(lambda x: float(reaching_rhs(x, b1, b2, n1, n2)), 1e6)
    t1 = float(reaching_time_bound(b1, b2, n1, n2))
    missing = 1e6 ** (1 - n1) / (b1 * (n1 - 1)) + TOL ** (1 - n2) / (b2 * (1 - n2))
    assert t1 - missing <= t <= t1


def test_paper_gains_per_joint() -> None:
    """T2 and T1 for §4.2.2's gains, per joint, and T = T1 + T2 (Theorem 1)."""
    k = np.array([100, 100, 100, 150, 500, 400, 600], float)
    lam = np.array([45, 45, 45, 35, 20, 20, 10], float)
    t2 = sliding_time_bound(k, lam, 1.2, 0.6)
    t1 = reaching_time_bound(1.0, 1.0, 1.7, 0.7)
    expect = np.log1p(k / lam) / (0.4 * k) + np.log1p(lam / k) / (lam * 0.2)
    np.testing.assert_allclose(t2, expect)
    assert float(t1) == pytest.approx(math.log(2) / 0.3 + math.log(2) / 0.7)
    np.testing.assert_allclose(settling_time_bound(k, lam, 1.2, 0.6, 1.0, 1.0, 1.7, 0.7), t1 + t2)
