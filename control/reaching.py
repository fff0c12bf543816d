"""The bi-power fixed-time reaching law (eqs 26-28).

Per joint, the bracket of eq 26 (what the law drives ``ṡ`` with):

.. math::

    ρ(s) = β_1 \\operatorname{sig}^{ν_1}(s) + β_2 \\operatorname{sig}^{ν_2}(s)
           + β_3 \\operatorname{sign}(s)                                  \\quad (eq 26)

with the piecewise exponents of eqs 27-28, the same pattern as the surface's:

- ``|s| > 1``: ``ν1 = ν1*`` (> 1), ``ν2 = 1``;
- ``|s| ≤ 1``: ``ν1 = 1``, ``ν2 = ν2*`` (0 < ν2* < 1).

The torque is ``τ_rl = −D Φ⁻¹R⁻¹ ρ(s)`` (``control._law`` applies the ``D Φ⁻¹R⁻¹``
factor, and the optional ``s_max`` saturation of s, off by default). In the ideal
closed loop (exact compensation, no disturbance) this gives
``ṡ = −β1 sig^ν1(s) − β2 sig^ν2(s) − β3 sign(s)``, whose reaching time is bounded by
eq 39 (``control.bounds.reaching_time_bound``).

*Robustness condition (``control.md`` §4):* with the law as written the closed loop is
``ṡ = R Φ D⁻¹ (τp + Ñ) − ρ(s)``; the paper's eqs 31, 38, 40 drop the ``R Φ D⁻¹``
factor. The condition that follows is ``β3_i ≥ |[R Φ D⁻¹ (τp + Ñ)]_i|``, and near the
settled band ``R Φ ≈ 1/φ_f`` (100 for φ_f = 0.01).

May import: ``numpy``, ``numba``.
"""

from __future__ import annotations

import numba

from .surface import sig, surface_exponents

__all__ = ["reaching", "reaching_rhs"]


@numba.vectorize(
    ["float64(float64, float64, float64, float64, float64, float64)"], cache=True, nopython=True
)
def reaching(
    s: float, b1: float, b2: float, b3: float, nu1s: float, nu2s: float
) -> float:  # pragma: no cover
    """``ρ(s)`` of eq 26 [1/s²] with the exponents of eqs 27-28 (a ufunc)."""
    n1, n2 = surface_exponents(s, nu1s, nu2s)
    sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    return b1 * sig(s, n1) + b2 * sig(s, n2) + b3 * sg


@numba.vectorize(
    ["float64(float64, float64, float64, float64, float64)"], cache=True, nopython=True
)
def reaching_rhs(
    s: float, b1: float, b2: float, nu1s: float, nu2s: float
) -> float:  # pragma: no cover
    """The ideal reaching phase of Theorem 2 (eq 46, β3 term dropped): ``ṡ = −ρ(s)|β3=0``."""
    return -reaching(s, b1, b2, 0.0, nu1s, nu2s)
