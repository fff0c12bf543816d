"""The fixed-time switching surface (eqs 10-13), its rate (eqs 22-25) and ``sig^p``.

Per joint, on the transformed error ε (``control.performance``; or ε := e for the laws
without the transform):

.. math::

    s = \\dot ε + K \\operatorname{sig}^{γ_1}(ε) + Λ \\operatorname{sig}^{γ_2}(ε)
                                                                      \\quad (eq 10)

with the piecewise exponents of eqs 11-12:

- ``|ε| > 1``: ``γ1 = γ1*`` (> 1), ``γ2 = 1``;
- ``|ε| ≤ 1``: ``γ1 = 1``, ``γ2 = γ2*`` (0 < γ2* < 1).

*Erratum (eq 12):* the paper prints ``γ*_ji`` in the ``|ε| ≤ 1`` branch of γ2; it means
``γ2*_i`` (the only exponent in (0, 1), as the text's own constraint says).

The surface is continuous at ``|ε| = 1`` because ``1^p = 1`` for every p (tested).

``sig^p(x) = |x|^p sign(x)`` with ``sign(0) = 0`` (eq 13). This module holds the one
definition of it in the project; it is a NumPy ufunc (arrays, broadcasting) that
compiled code can also call on scalars.

The rate term of eq 24 (what ``ṡ`` adds beyond ``ε̈``), with Remark 1's saturation
(eq 25, ``sat(x, μ) = clip(x, −μ, μ)``):

.. math::

    K γ_1 |ε|^{γ_1 - 1} \\dot ε + Λ γ_2 \\operatorname{sat}(|ε|^{γ_2 - 1} \\dot ε, μ)

Remark 1 substitutes the *whole* term ``[ε]^{γ2−I} ε̇`` by its saturation, so ``sat``
acts in both branches (in ``|ε| > 1`` it clips ``ε̇`` itself). We follow the text.
At ``ε = 0`` exactly, ``|ε|^{γ2−1} ε̇`` is read as its limit, ``±∞ → ±μ`` (0 if ε̇ = 0),
and ``|ε|^0 = 1``: never NaN.

May import: ``numpy``, ``numba``.
"""

from __future__ import annotations

import numba

__all__ = [
    "sig",
    "sliding_rhs",
    "surface",
    "surface_exponents",
    "surface_rate",
    "surface_terms",
]


@numba.vectorize(["float64(float64, float64)"], cache=True, nopython=True)
def sig(x: float, p: float) -> float:  # pragma: no cover
    """``sig^p(x) = |x|^p sign(x)`` (eq 13's sign: ``sig^p(0) = 0``); a ufunc."""
    if x > 0.0:
        return x if p == 1.0 else x**p
    if x < 0.0:
        return x if p == 1.0 else -((-x) ** p)
    return 0.0


@numba.njit(cache=True, nogil=True)
def surface_exponents(
    x: float, p1_star: float, p2_star: float
) -> tuple[float, float]:  # pragma: no cover
    """``(p1, p2)`` of eqs 11-12 (and 27-28 for the reaching law) at ``x``.

    ``|x| > 1`` → ``(p1*, 1)``; ``|x| ≤ 1`` → ``(1, p2*)``.
    """
    if abs(x) > 1.0:
        return p1_star, 1.0
    return 1.0, p2_star


@numba.vectorize(
    ["float64(float64, float64, float64, float64, float64)"], cache=True, nopython=True
)
def surface_terms(
    eps: float, k: float, lam: float, g1s: float, g2s: float
) -> float:  # pragma: no cover
    """``K sig^γ1(ε) + Λ sig^γ2(ε)`` (eq 10 without ε̇), piecewise exponents of eqs 11-12."""
    g1, g2 = surface_exponents(eps, g1s, g2s)
    return k * sig(eps, g1) + lam * sig(eps, g2)


@numba.vectorize(
    ["float64(float64, float64, float64, float64, float64, float64)"], cache=True, nopython=True
)
def surface(
    eps: float, eps_dot: float, k: float, lam: float, g1s: float, g2s: float
) -> float:  # pragma: no cover
    """``s`` of eq 10 [1/s]; ``k``, ``lam`` > 0, ``g1s`` = γ1* > 1, ``g2s`` = γ2* ∈ (0, 1)."""
    return eps_dot + surface_terms(eps, k, lam, g1s, g2s)


@numba.vectorize(
    ["float64(float64, float64, float64, float64, float64)"], cache=True, nopython=True
)
def sliding_rhs(
    eps: float, k: float, lam: float, g1s: float, g2s: float
) -> float:  # pragma: no cover
    """The ideal sliding phase, eq 16: ``ε̇ = −K sig^γ1(ε) − Λ sig^γ2(ε)`` (s ≡ 0)."""
    return -surface_terms(eps, k, lam, g1s, g2s)


@numba.vectorize(
    ["float64(float64, float64, float64, float64, float64, float64, float64)"],
    cache=True,
    nopython=True,
)
def surface_rate(
    eps: float, eps_dot: float, k: float, lam: float, g1s: float, g2s: float, mu: float
) -> float:  # pragma: no cover
    """``K γ1 |ε|^(γ1−1) ε̇ + Λ γ2 sat(|ε|^(γ2−1) ε̇, μ)`` (eq 24's last terms, eq 25)."""
    g1, g2 = surface_exponents(eps, g1s, g2s)
    a = abs(eps)
    t1 = eps_dot if g1 == 1.0 else a ** (g1 - 1.0) * eps_dot
    if g2 == 1.0:
        x = eps_dot
    elif a > 0.0:
        x = eps_dot * a ** (g2 - 1.0)
    elif eps_dot > 0.0:
        x = mu
    elif eps_dot < 0.0:
        x = -mu
    else:
        x = 0.0
    if x > mu:
        x = mu
    elif x < -mu:
        x = -mu
    return k * g1 * t1 + lam * g2 * x
