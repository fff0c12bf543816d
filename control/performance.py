"""Prescribed performance: the envelope φ(t) (eq 4) and the error transform (eqs 6-9).

Per joint, with ``e = θ − θd`` [rad] (the paper's θ̃):

.. math::

    φ(t) = (φ_0 - φ_f) e^{-α t} + φ_f,\\quad
    \\dot φ = -α (φ_0 - φ_f) e^{-α t},\\quad
    \\ddot φ = α^2 (φ_0 - φ_f) e^{-α t}                        \\quad (eq 4)

    ε = ½[\\ln(φ + e) - \\ln(φ - e)] = \\operatorname{atanh}(e/φ),\\quad e = φ \\tanh ε
                                                                  \\quad (eqs 6-8)

    \\dot ε = R (φ \\dot e - \\dot φ e),\\quad R = 1/(φ^2 - e^2),\\quad
    \\dot R = -(2 φ \\dot φ - 2 e \\dot e) R^2                    \\quad (eq 9)

(the paper names Ṙ but never writes it; the expression above is its derivative).

**The band's edge (silent in the paper, ``control.md`` §1).** ε is undefined once
``|e| ≥ φ``, and the law's authority ``Φ⁻¹R⁻¹ = (φ² − e²)/φ`` (``gain_inv``) vanishes
there. So ``e/φ`` is clipped to ``r_c = ±(1 − δ)`` inside atanh, and beyond the clip
the transform is *continued linearly* (C¹: value and slope match at ``r_c``):

.. math::

    ε = \\operatorname{atanh}(r_c) + \\frac{e/φ - r_c}{κ},\\quad κ = 1 - r_c^2 = δ(2 - δ),
    \\quad R = \\frac{1}{φ^2 κ},\\quad \\dot ε = R (φ \\dot e - \\dot φ e),\\quad
    \\dot R = -2 \\frac{\\dot φ}{φ} R

(the exact derivatives of the continued transform, so eqs 22-24 stay exact there).
The sample is reported as a *band violation* when ``|e| ≥ φ`` (the true error).

Why this form (``control.md`` §7, "band-edge authority collapse"):

- the authority stays at ``φ κ`` (≈ 0.0975 φ for δ = 0.05) instead of → 0, so the
  torque that pulls the error back does not collapse;
- ε keeps growing with e outside the band, so the law still *sees* how far out it is
  (a plain clip freezes ε at ``atanh(1 − δ)``);
- a plain clip evaluated with the measured ė keeps eq 24's curvature term
  ``Ṙ(Φė − Φ̇e) ∝ e ė² R²``: with ``R ~ 1/(φ² κ)`` it is a velocity-squared gain of
  ~20 ė²/φ rad/s² that made the sampled loop diverge on ETS-MARSE with a patient's arm
  as the unmodelled load (bang-bang torques at 1 kHz). The continuation has no such
  term (``ε`` is linear in e there).

Nothing here can produce NaN/Inf for finite inputs (``φ ≥ φ_f > 0``, ``0 < δ < 1``).
``δ = 0.05`` is the default (sessions and reproduction: inside ``|e| < 0.95 φ`` it
changes nothing).

The scalar kernels (``*_scalar``) are the single definition of the maths; the fused
control kernel (``control._law``) calls them, and the array functions wrap them.
May import: ``numpy``, ``numba``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from .base import InvalidGain

__all__ = [
    "DEFAULT_DELTA",
    "Envelope",
    "Transformed",
    "envelope_scalar",
    "inverse_transform",
    "transform",
    "transform_scalar",
]

Vec = npt.NDArray[np.float64]
Bools = npt.NDArray[np.bool_]

DEFAULT_DELTA = 0.05
"""Clip margin δ: ``|e/φ| ≤ 1 − δ`` inside the transform (sessions; ``control.md`` §7)."""


@numba.njit(cache=True, nogil=True)
def envelope_scalar(
    t: float, phi0: float, phif: float, alpha: float
) -> tuple[float, float, float]:  # pragma: no cover
    """``(φ, φ̇, φ̈)`` of eq 4 at ``t`` [s] (``t < 0`` is held at 0)."""
    tt = t if t > 0.0 else 0.0
    a = (phi0 - phif) * math.exp(-alpha * tt)
    return a + phif, -alpha * a, alpha * alpha * a


@numba.njit(cache=True, nogil=True)
def transform_scalar(
    e: float, ed: float, phi: float, dphi: float, delta: float
) -> tuple[float, float, float, float, float, bool]:  # pragma: no cover
    """One joint of eqs 8-9, continued linearly beyond ``|e/φ| = 1 − δ``.

    Returns ``(ε, ε̇, R, Ṙ, Φ⁻¹R⁻¹, extended)``; ``extended`` says the sample lies in
    the linear continuation. The band violation is ``|e| ≥ φ`` (checked by callers).
    """
    r = e / phi
    lim = 1.0 - delta
    u = phi * ed - dphi * e
    if -lim <= r <= lim:
        den = phi * phi - e * e  # ≥ φ² δ (2 − δ) > 0
        big_r = 1.0 / den
        return (
            math.atanh(r),
            big_r * u,
            big_r,
            -(2.0 * phi * dphi - 2.0 * e * ed) * big_r * big_r,
            den / phi,
            False,
        )
    rc = lim if r > 0.0 else -lim
    kappa = delta * (2.0 - delta)  # 1 − r_c²
    big_r = 1.0 / (phi * phi * kappa)
    return (
        math.atanh(rc) + (r - rc) / kappa,
        big_r * u,
        big_r,
        -2.0 * (dphi / phi) * big_r,
        phi * kappa,
        True,
    )


@numba.njit(cache=True, nogil=True)
def _transform_arrays(
    e: Vec, ed: Vec, phi: Vec, dphi: Vec, delta: Vec
) -> tuple[Vec, Bools, Bools]:  # pragma: no cover
    m = e.shape[0]
    out = np.empty((5, m))
    viol = np.empty(m, dtype=np.bool_)
    ext = np.empty(m, dtype=np.bool_)
    for i in range(m):
        a, b, c, d, g, x = transform_scalar(e[i], ed[i], phi[i], dphi[i], delta[i])
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = a, b, c, d, g
        viol[i] = abs(e[i]) >= phi[i]
        ext[i] = x
    return out, viol, ext


class Transformed(NamedTuple):
    """Result of :func:`transform`, every field ``(n,)``."""

    eps: Vec  # ε (eq 8), dimensionless
    eps_dot: Vec  # ε̇ (eq 9) [1/s]
    R: Vec  # diag of R = 1/(φ² − e_c²) [1/rad²]
    R_dot: Vec  # diag of Ṙ [1/(rad² s)]
    gain_inv: Vec  # diag of Φ⁻¹R⁻¹ = (φ² − e²)/φ [rad]: the law's authority
    violation: npt.NDArray[np.bool_]  # |e| ≥ φ
    extended: npt.NDArray[np.bool_]  # |e/φ| > 1 − δ: in the linear continuation


def _vec(x: float | Sequence[float] | Vec, m: int) -> Vec:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=np.float64), (m,)))


def transform(
    e: Vec | Sequence[float],
    e_dot: Vec | Sequence[float],
    phi: Vec | Sequence[float] | float,
    phi_dot: Vec | Sequence[float] | float,
    delta: float = DEFAULT_DELTA,
) -> Transformed:
    """Eqs 8-9 (with the edge clip of this module's docstring), elementwise.

    ``e`` (m,) [rad], ``e_dot`` (m,) [rad/s], ``phi`` > 0 and ``phi_dot`` (m,) or
    scalar (from :meth:`Envelope.at`), ``0 < delta < 1``.
    """
    if not 0.0 < delta < 1.0:
        raise InvalidGain(f"delta = {delta!r}: the band clip margin must be in (0, 1)")
    ev = np.atleast_1d(np.asarray(e, dtype=np.float64)).ravel()
    m = ev.shape[0]
    out, viol, ext = _transform_arrays(
        np.ascontiguousarray(ev),
        _vec(e_dot, m),
        _vec(phi, m),
        _vec(phi_dot, m),
        _vec(delta, m),
    )
    return Transformed(out[0], out[1], out[2], out[3], out[4], viol, ext)


def inverse_transform(eps: Vec | float, phi: Vec | float, delta: float = DEFAULT_DELTA) -> Vec:
    """``e = φ tanh ε`` (eqs 6-7) [rad], and the inverse of the linear continuation.

    For ``|ε| > atanh(1 − δ)``: ``e = φ (r_c + (ε − atanh r_c)(1 − r_c²))``.
    """
    if not 0.0 < delta < 1.0:
        raise InvalidGain(f"delta = {delta!r}: the band clip margin must be in (0, 1)")
    ev = np.asarray(eps, dtype=np.float64)
    ph = np.asarray(phi, dtype=np.float64)
    lim = 1.0 - delta
    ec = math.atanh(lim)
    rc = np.where(ev > 0, lim, -lim)
    lin = rc + (ev - np.sign(ev) * ec) * delta * (2.0 - delta)
    return np.asarray(ph * np.where(np.abs(ev) <= ec, np.tanh(ev), lin))


@dataclass(frozen=True)
class Envelope:
    """The prescribed-performance envelope of eq 4, per joint.

    ``phi0`` > ``phif`` > 0 [rad] and ``alpha`` > 0 [1/s], each ``(n,)``.
    """

    phi0: tuple[float, ...]
    phif: tuple[float, ...]
    alpha: tuple[float, ...]

    def __post_init__(self) -> None:
        p0, pf, a = (np.asarray(x, dtype=float) for x in (self.phi0, self.phif, self.alpha))
        if not (p0.shape == pf.shape == a.shape and p0.ndim == 1):
            raise InvalidGain("phi0, phif and alpha must be (n,) sequences of one length")
        if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(pf)) and np.all(np.isfinite(a))):
            raise InvalidGain("phi0, phif, alpha must be finite")
        if not np.all(pf > 0):
            raise InvalidGain(f"phif = {pf.tolist()}: eq 4 needs phif > 0 [rad]")
        if not np.all(p0 > pf):
            raise InvalidGain(f"phi0 = {p0.tolist()}: eq 4 needs phi0 > phif = {pf.tolist()}")
        if not np.all(a > 0):
            raise InvalidGain(f"alpha = {a.tolist()}: eq 4 needs alpha > 0 [1/s]")

    @property
    def n(self) -> int:
        return len(self.phi0)

    def at(self, t: float | Vec) -> tuple[Vec, Vec, Vec]:
        """``(φ, φ̇, φ̈)`` at ``t`` [s]: each ``(n,)`` for scalar t, ``(len(t), n)`` for an array."""
        p0, pf, a = (np.asarray(x, dtype=float) for x in (self.phi0, self.phif, self.alpha))
        tt = np.maximum(np.asarray(t, dtype=float), 0.0)[..., None]
        ex = (p0 - pf) * np.exp(-a * tt)
        return ex + pf, -a * ex, a * a * ex
