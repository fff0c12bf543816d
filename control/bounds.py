"""The fixed-time bounds of the proposed law: sliding T2 (eqs 14/21), reaching T1 (eq 39).

Per joint, vectors ``(n,)`` [s]:

.. math::

    T_{2} = \\frac{\\ln(1 + k/λ)}{(1 - γ_2^*) k} + \\frac{\\ln(1 + λ/k)}{λ (γ_1^* - 1)}
                                                              \\quad (eq 14 = eq 21)

    T_{1} = \\frac{\\ln(1 + β_1/β_2)}{β_1 (1 - ν_2^*)} + \\frac{\\ln(1 + β_2/β_1)}{β_2 (ν_1^* - 1)}
                                                              \\quad (eq 39)

Eqs 14 and 21 print different-looking first terms (``ln(1 + k/λ)/k̲`` vs
``ln(1 + k̲/λ̲)/k̲``); they agree because ``k̲/λ̲ = k/λ`` (both scaled by ``1 − γ2*``).

T2 is exact, not merely a bound, for the ideal sliding phase started at ``|ε| → ∞``:
the first term is the time from ``|ε| = 1`` to 0 (``|ε| ≤ 1`` branch), the second
from ``∞`` to 1. Likewise T1 for ``ṡ = −β1 sig^ν1(s) − β2 sig^ν2(s)`` (β3 = 0; a
positive β3 only shortens the reaching). ``T = T1 + T2`` (Theorem 1).

May import: ``numpy``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["reaching_time_bound", "settling_time_bound", "sliding_time_bound"]

Vec = npt.NDArray[np.float64]
ArrayLike = float | Sequence[float] | Vec


def _bipower_time(a: ArrayLike, b: ArrayLike, p_hi: ArrayLike, p_lo: ArrayLike) -> Vec:
    """Time for ``ẋ = −a sig^{p1}(x) − b sig^{p2}(x)`` (switching at |x| = 1) from ∞ to 0."""
    a_, b_, hi, lo = (np.asarray(x, dtype=np.float64) for x in (a, b, p_hi, p_lo))
    return np.log1p(a_ / b_) / ((1.0 - lo) * a_) + np.log1p(b_ / a_) / (b_ * (hi - 1.0))


def sliding_time_bound(k: ArrayLike, lam: ArrayLike, gamma1: ArrayLike, gamma2: ArrayLike) -> Vec:
    """T2 of eq 14/21 [s]: ``k``, ``lam`` > 0, ``gamma1`` = γ1* > 1, ``gamma2`` = γ2* ∈ (0, 1)."""
    return _bipower_time(k, lam, gamma1, gamma2)


def reaching_time_bound(b1: ArrayLike, b2: ArrayLike, nu1: ArrayLike, nu2: ArrayLike) -> Vec:
    """T1 of eq 39 [s]: ``b1``, ``b2`` > 0, ``nu1`` = ν1* > 1, ``nu2`` = ν2* ∈ (0, 1)."""
    return _bipower_time(b1, b2, nu1, nu2)


def settling_time_bound(
    k: ArrayLike,
    lam: ArrayLike,
    gamma1: ArrayLike,
    gamma2: ArrayLike,
    b1: ArrayLike,
    b2: ArrayLike,
    nu1: ArrayLike,
    nu2: ArrayLike,
) -> Vec:
    """``T = T1 + T2`` of Theorem 1 (eq 20) [s]."""
    return reaching_time_bound(b1, b2, nu1, nu2) + sliding_time_bound(k, lam, gamma1, gamma2)
