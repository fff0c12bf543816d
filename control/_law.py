"""Fused per-step kernels of the controllers (private).

Why fused: a 7-DoF update has to stay ≲ 25 µs. Each tiny NumPy ufunc costs ~0.3 µs of
dispatch, and the composed law needs ~60 of them per step; one compiled call costs
~1-2 µs with all its arrays. So each law is one ``numba`` kernel that reads the
sample, writes the diagnostics rows in place and returns a status. The *maths* is not
redefined here: the kernels call the scalar definitions of ``control.performance``
(eqs 4, 8-9), ``control.surface`` (eqs 10-13, 24-25, ``sig``), ``control.reaching``
(eqs 26-28) and ``control.rbf`` (eqs 33-36, 44).

Layouts (SI units, every row ``(n,)``):

- parameter block ``P`` (rows ``P_*``) of the composed law; baselines use their own
  small blocks (``B_*``);
- workspace ``W`` (rows ``W_*``): rows 0-6 are the :class:`control.base.Diagnostics`
  rows (e, φ, ε, s, τ_eq, τ_rl, τ_nn), then the command τ and scratch.

Status codes: ``OK``; ``BAD_OUTPUT`` if a torque came out non-finite (the caller holds
its last finite command and flags it).

May import: ``numpy``, ``numba`` and the part modules of ``control``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from .performance import envelope_scalar, transform_scalar
from .rbf import adapt_weights, rbf_features, rbf_predict
from .reaching import reaching
from .surface import sig, surface, surface_rate

Vec = npt.NDArray[np.float64]
Arr = npt.NDArray[np.float64]

OK, BAD_OUTPUT = 0, 2

# workspace rows (0-6 = Diagnostics rows); W_X1..W_X3 are scratch vectors and the
# n rows from W_ROWS on the scratch matrix of :func:`_solve`, so that no step allocates
W_E, W_PHI, W_EPS, W_S, W_TEQ, W_TRL, W_TNN, W_TAU, W_V1, W_V2, W_U, W_B = range(12)
W_X1, W_X2, W_X3 = 12, 13, 14
W_ROWS = 15


def workspace_rows(n: int) -> int:
    """Rows of a law's workspace ``w`` (shape ``(workspace_rows(n), n)``) for n joints."""
    return W_ROWS + n


# composed-law parameter rows
(
    P_K,
    P_LAM,
    P_G1,
    P_G2,
    P_MU,
    P_B1,
    P_B2,
    P_B3,
    P_NU1,
    P_NU2,
    P_PHI0,
    P_PHIF,
    P_ALPHA,
    P_DELTA,
    P_RATE,
    P_SMAX,
    P_EDF,
    P_TMAX,
) = range(18)
P_ROWS = 18

# compensator / adaptation modes of the composed law
COMP_NONE, COMP_MODEL, COMP_RBF = 0, 1, 2
ADAPT_OFF, ADAPT_PAPER, ADAPT_LYAPUNOV = 0, 1, 2

# band rows shared by every block (the reporting envelope, eq 4)
BAND_PHI0, BAND_PHIF, BAND_ALPHA = 0, 1, 2


@numba.njit(cache=True, nogil=True)
def all_finite(a: Vec, b: Vec, c: Vec, d: Vec, e: Vec) -> bool:  # pragma: no cover
    """Whether five (n,) arrays are all finite (the sample and the reference)."""
    for x in (a, b, c, d, e):
        for i in range(x.shape[0]):
            if not math.isfinite(x[i]):
                return False
    return True


@numba.njit(cache=True, nogil=True)
def _band(
    w: Arr,
    i: int,
    e: float,
    phi: float,
    dt: float,
    viol: npt.NDArray[np.bool_],
    count: npt.NDArray[np.int64],
    run: Vec,
) -> None:  # pragma: no cover
    """Band bookkeeping of joint i: ``|e| ≥ φ`` is a violation (eq 5 broken)."""
    w[W_E, i] = e
    w[W_PHI, i] = phi
    if abs(e) >= phi:
        viol[i] = True
        count[i] += 1
        run[i] += dt
    else:
        viol[i] = False
        run[i] = 0.0


@numba.njit(cache=True, nogil=True)
def _finish(w: Arr, dmat: Arr, n: int) -> bool:  # pragma: no cover
    """``τ_eq = D V1``, ``τ_rl = D V2``, ``τ = τ_eq + τ_rl + τ_nn``; False if non-finite."""
    ok = True
    for i in range(n):
        a = 0.0
        b = 0.0
        for j in range(n):
            a += dmat[i, j] * w[W_V1, j]
            b += dmat[i, j] * w[W_V2, j]
        w[W_TEQ, i] = a
        w[W_TRL, i] = b
        t = a + b + w[W_TNN, i]
        w[W_TAU, i] = t
        if not math.isfinite(t):
            ok = False
    return ok


@numba.njit(cache=True, nogil=True)
def _solve(a: Arr, b: Vec, out: Vec, w: Arr) -> bool:  # pragma: no cover
    """``out = a⁻¹ b`` for a small (n, n) ``a``, Gaussian elimination with partial pivoting.

    (Not Cholesky: the printed eq 48 arm's D is indefinite near θ2 = 0.) False if ``a``
    is numerically singular or the result is not finite. ``a`` and ``b`` are left
    untouched: the elimination works on copies in the workspace ``w`` (rows
    ``W_ROWS..W_ROWS+n-1`` for ``a``, row ``W_X3`` for ``b``; no allocation).
    """
    n = b.shape[0]
    m = w[W_ROWS : W_ROWS + n]
    r_ = w[W_X3]
    for i in range(n):
        for j in range(n):
            m[i, j] = a[i, j]
        r_[i] = b[i]
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(m[r, c]) > abs(m[piv, c]):
                piv = r
        if abs(m[piv, c]) < 1e-300:
            return False
        if piv != c:
            for j in range(c, n):
                m[c, j], m[piv, j] = m[piv, j], m[c, j]
            r_[c], r_[piv] = r_[piv], r_[c]
        for r in range(c + 1, n):
            f = m[r, c] / m[c, c]
            for j in range(c, n):
                m[r, j] -= f * m[c, j]
            r_[r] -= f * r_[c]
    for i in range(n - 1, -1, -1):
        acc = r_[i]
        for j in range(i + 1, n):
            acc -= m[i, j] * out[j]
        out[i] = acc / m[i, i]
        if not math.isfinite(out[i]):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def composite_step(
    q: Vec,
    qd: Vec,
    rq: Vec,
    rqd: Vec,
    rqdd: Vec,
    dmat: Arr,
    model: Vec,
    p: Arr,
    w: Arr,
    viol: npt.NDArray[np.bool_],
    count: npt.NDArray[np.int64],
    run: Vec,
    t: float,
    dt: float,
    use_pp: bool,
    comp: int,
    adapt: int,
    c: Arr,
    a: Arr,
    owner: npt.NDArray[np.int64],
    wt: Arr,
    phi_buf: Vec,
    sigma: float,
    w_max: float,
    edf: Vec,
    edf_ready: bool,
) -> int:  # pragma: no cover
    """One step of the composed law, eq 37: ``τ = τ_eq + τ_rl + τ_nn``.

    Per joint (``control.md`` §§1-5), with ``b = RΦ`` and ``b⁻¹ = Φ⁻¹R⁻¹``:

    - transform (``use_pp``): ε, ε̇, R, Ṙ of eqs 8-9 (edge-clipped); else ε := e,
      ``b = 1`` and the drift below is 0;
    - surface ``s`` (eq 10); ``τ0 = Ṙ(Φė − Φ̇e) − RΦ̈e + Kγ1|ε|^(γ1−1)ε̇
      + Λγ2 sat(|ε|^(γ2−1)ε̇, μ)`` (eqs 24-25);
    - ``τ_eq = D(θ̈d − b⁻¹ τ0)`` (eq 23), ``τ_rl = −D b⁻¹ ρ(s)`` (eq 26);
    - ``τ_nn``: ``comp = COMP_RBF`` → ``−Ŵᵀφ(X)`` (eq 37), then ``Ŵ`` takes one Euler
      step of eq 44 (``adapt``); ``COMP_MODEL`` → ``model`` (= ``C q̇ + G``, reading
      (b) of ``control.md`` §7); ``COMP_NONE`` → 0.

    Hardening switches (declared deviations, each off at its default; ``FtsmcGains``):
    ``P_EDF`` the smoothing factor a ∈ (0, 1] of a first-order low-pass on ė inside the
    law (``edf`` (n,) its state, started at the first sample unless ``edf_ready``; a = 1:
    none); ``P_TMAX`` a saturation of τ per joint [N·m] inside the law, eq 44 holding
    still while any joint saturates (anti-wind-up).
    """
    n = q.shape[0]
    for i in range(n):
        phi, dphi, ddphi = envelope_scalar(t, p[P_PHI0, i], p[P_PHIF, i], p[P_ALPHA, i])
        e = q[i] - rq[i]
        ed = qd[i] - rqd[i]
        a_f = p[P_EDF, i]
        if a_f < 1.0:
            if not edf_ready:
                edf[i] = ed
            edf[i] += a_f * (ed - edf[i])
            ed = edf[i]
        _band(w, i, e, phi, dt, viol, count, run)
        if use_pp:
            eps, epsd, big_r, rd, ginv, _ = transform_scalar(e, ed, phi, dphi, p[P_DELTA, i])
            drift = rd * (phi * ed - dphi * e) - big_r * ddphi * e
            b = big_r * phi
        else:
            eps, epsd, ginv, drift, b = e, ed, 1.0, 0.0, 1.0
        k, lam, g1, g2 = p[P_K, i], p[P_LAM, i], p[P_G1, i], p[P_G2, i]
        s = surface(eps, epsd, k, lam, g1, g2)
        tau0 = drift + surface_rate(eps, epsd, k, lam, g1, g2, p[P_MU, i])
        smax = p[P_SMAX, i]
        ss = s if abs(s) <= smax else (smax if s > 0.0 else -smax)
        rho = reaching(ss, p[P_B1, i], p[P_B2, i], p[P_B3, i], p[P_NU1, i], p[P_NU2, i])
        w[W_EPS, i] = eps
        w[W_S, i] = s
        w[W_V1, i] = rqdd[i] - ginv * tau0
        w[W_V2, i] = -ginv * rho
        w[W_U, i] = ss
        w[W_B, i] = b
        w[W_TNN, i] = model[i] if comp == COMP_MODEL else 0.0
    if comp == COMP_RBF:
        rbf_features(q, qd, c, a, phi_buf)
        nhat = w[W_X1]
        rbf_predict(phi_buf, wt, owner, nhat)
        for i in range(n):
            w[W_TNN, i] = -nhat[i]
    if not _finish(w, dmat, n):
        return BAD_OUTPUT
    saturated = False
    for i in range(n):
        lim = p[P_TMAX, i]
        if abs(w[W_TAU, i]) > lim:
            w[W_TAU, i] = lim if w[W_TAU, i] > 0.0 else -lim
            saturated = True
    if comp == COMP_RBF and adapt != ADAPT_OFF and not saturated:
        u = w[W_X2]
        ok = True
        if adapt == ADAPT_LYAPUNOV:
            for i in range(n):
                w[W_B, i] *= w[W_U, i]
            ok = _solve(dmat, w[W_B], u, w)
        else:
            for i in range(n):
                u[i] = w[W_U, i]
        if ok:  # never let a bad sample corrupt Ŵ
            adapt_weights(wt, phi_buf, owner, u, p[P_RATE], dt, sigma, w_max)
    return OK


# ------------------------------------------------------------------ baselines
# NFTSMC (eq 49) parameter rows
N_L1, N_L2, N_A1, N_A2, N_K1, N_K2, N_K3, N_FLOOR = range(3, 11)
N_ROWS = 11


@numba.njit(cache=True, nogil=True)
def nftsmc_step(
    q: Vec,
    qd: Vec,
    rq: Vec,
    rqd: Vec,
    rqdd: Vec,
    dmat: Arr,
    model: Vec,
    p: Arr,
    w: Arr,
    viol: npt.NDArray[np.bool_],
    count: npt.NDArray[np.int64],
    run: Vec,
    t: float,
    dt: float,
) -> int:  # pragma: no cover
    """Controller 1 of §4.1, eq 49 (non-singular fast terminal SMC).

    ``s̄ = e + λ1 sig^α1(e) + λ2 sig^α2(ė)``;
    ``ë* = −(λ2 α2)⁻¹ [sig^(2−α2)(ė)(1 + λ1 α1 |e|^(α1−1))
    + max(|ė|, ė_min)^(1−α2) (K1 sig^0.5(s̄) + K2 sig^1.5(s̄))]``;
    ``τ = D(θ̈d + ë* − K3 sign(s̄)) + C q̇ + G``. ``|ė|^(1−α2) ė = sig^(2−α2)(ė)`` is
    bounded and kept exact; only the reaching terms carry the guarded factor.
    """
    n = q.shape[0]
    for i in range(n):
        phi, _, _ = envelope_scalar(t, p[BAND_PHI0, i], p[BAND_PHIF, i], p[BAND_ALPHA, i])
        e = q[i] - rq[i]
        ed = qd[i] - rqd[i]
        _band(w, i, e, phi, dt, viol, count, run)
        l1, l2, a1, a2 = p[N_L1, i], p[N_L2, i], p[N_A1, i], p[N_A2, i]
        s = e + l1 * sig(e, a1) + l2 * sig(ed, a2)
        inv = 1.0 / (l2 * a2)
        ae = abs(e)
        eq = -inv * sig(ed, 2.0 - a2) * (1.0 + l1 * a1 * (ae ** (a1 - 1.0)))
        ged = max(abs(ed), p[N_FLOOR, i])
        sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        rl = -inv * ged ** (1.0 - a2) * (p[N_K1, i] * sig(s, 0.5) + p[N_K2, i] * sig(s, 1.5))
        w[W_EPS, i] = e
        w[W_S, i] = s
        w[W_V1, i] = rqdd[i] + eq
        w[W_V2, i] = rl - p[N_K3, i] * sg
        w[W_TNN, i] = model[i]
    return OK if _finish(w, dmat, n) else BAD_OUTPUT


# FxTSMC (eq 50) parameter rows
F_L1, F_L2, F_L3, F_D1, F_D2, F_K1, F_K2, F_K3, F_FLOOR = range(3, 12)
F_ROWS = 12


@numba.njit(cache=True, nogil=True)
def fxtsmc_step(
    q: Vec,
    qd: Vec,
    rq: Vec,
    rqd: Vec,
    rqdd: Vec,
    dmat: Arr,
    model: Vec,
    p: Arr,
    w: Arr,
    viol: npt.NDArray[np.bool_],
    count: npt.NDArray[np.int64],
    run: Vec,
    t: float,
    dt: float,
) -> int:  # pragma: no cover
    """Controller 2 of §4.1, eq 50 (fixed-time SMC), with the ``D θ̈d`` erratum fixed.

    ``s = ė + λ1 sig^δ1(e) + λ2 sig^δ2(e) + λ3 e``;
    ``τ = −D(λ1 δ1 max(|e|, e_min)^(δ1−1) + λ2 δ2 |e|^(δ2−1) + λ3) ė
    − D(K1 sig^0.5(s) + K2 sig^1.5(s) + K3 s) + D θ̈d + C q̇ + G``.
    """
    n = q.shape[0]
    for i in range(n):
        phi, _, _ = envelope_scalar(t, p[BAND_PHI0, i], p[BAND_PHIF, i], p[BAND_ALPHA, i])
        e = q[i] - rq[i]
        ed = qd[i] - rqd[i]
        _band(w, i, e, phi, dt, viol, count, run)
        l1, l2, l3, d1, d2 = p[F_L1, i], p[F_L2, i], p[F_L3, i], p[F_D1, i], p[F_D2, i]
        s = ed + l1 * sig(e, d1) + l2 * sig(e, d2) + l3 * e
        ae = abs(e)
        g = l1 * d1 * max(ae, p[F_FLOOR, i]) ** (d1 - 1.0) + l2 * d2 * ae ** (d2 - 1.0) + l3
        w[W_EPS, i] = e
        w[W_S, i] = s
        w[W_V1, i] = rqdd[i] - g * ed
        w[W_V2, i] = -(p[F_K1, i] * sig(s, 0.5) + p[F_K2, i] * sig(s, 1.5) + p[F_K3, i] * s)
        w[W_TNN, i] = model[i]
    return OK if _finish(w, dmat, n) else BAD_OUTPUT


# PD + gravity and computed torque parameter rows
G_KP, G_KD = 3, 4
G_ROWS = 5


@numba.njit(cache=True, nogil=True)
def pd_step(
    q: Vec,
    qd: Vec,
    rq: Vec,
    rqd: Vec,
    rqdd: Vec,
    dmat: Arr,
    model: Vec,
    p: Arr,
    w: Arr,
    viol: npt.NDArray[np.bool_],
    count: npt.NDArray[np.int64],
    run: Vec,
    t: float,
    dt: float,
    computed_torque: bool,
) -> int:  # pragma: no cover
    """PD + gravity ``τ = −Kp e − Kd ė + G`` (``dmat`` unused), or computed torque
    ``τ = D(θ̈d − Kd ė − Kp e) + model`` (``model`` = ``C q̇ + G`` [+ F])."""
    n = q.shape[0]
    for i in range(n):
        phi, _, _ = envelope_scalar(t, p[BAND_PHI0, i], p[BAND_PHIF, i], p[BAND_ALPHA, i])
        e = q[i] - rq[i]
        ed = qd[i] - rqd[i]
        _band(w, i, e, phi, dt, viol, count, run)
        w[W_EPS, i] = e
        w[W_S, i] = 0.0
        pd = -p[G_KP, i] * e - p[G_KD, i] * ed
        w[W_TNN, i] = model[i]
        if computed_torque:
            w[W_V1, i] = rqdd[i] + pd
        else:
            w[W_V1, i] = pd
        w[W_V2, i] = 0.0
    if computed_torque:
        return OK if _finish(w, dmat, n) else BAD_OUTPUT
    ok = True
    for i in range(n):
        w[W_TEQ, i] = w[W_V1, i]
        w[W_TRL, i] = 0.0
        t_ = w[W_V1, i] + w[W_TNN, i]
        w[W_TAU, i] = t_
        if not math.isfinite(t_):
            ok = False
    return OK if ok else BAD_OUTPUT


# computed torque + disturbance observer parameter rows
O_KP, O_KD, O_C, O_MAX = 3, 4, 5, 6
O_ROWS = 7


@numba.njit(cache=True, nogil=True)
def ctdob_step(
    q: Vec,
    qd: Vec,
    rq: Vec,
    rqd: Vec,
    rqdd: Vec,
    dmat: Arr,
    model: Vec,
    p: Arr,
    w: Arr,
    viol: npt.NDArray[np.bool_],
    count: npt.NDArray[np.int64],
    run: Vec,
    t: float,
    dt: float,
    effort: Vec,
    z: Vec,
    dhat: Vec,
    fresh: bool,
) -> int:  # pragma: no cover
    """Computed torque with the nonlinear disturbance observer of Chen et al. (2000).

    ``d̂ = clip(z + c∘q̇, ±d_max)``; ``τ = clip(D(θ̈d − Kd ė − Kp e) + N − d̂, ±effort)``
    (the law saturates its own command, so the observer sees the torque applied); then,
    on a fresh sample, one Euler step ``z ← z + dt c∘D⁻¹(N − τ − d̂)`` and the projection
    ``z ← clip(z + c∘q̇, ±d_max) − c∘q̇`` (no wind-up past the bound). ``model`` = N =
    ``C q̇ + G (+ F)`` (n,) [N·m]; ``z``, ``dhat`` (n,) [N·m] are the observer's state
    and its estimate, updated in place.
    """
    n = q.shape[0]
    for i in range(n):
        phi, _, _ = envelope_scalar(t, p[BAND_PHI0, i], p[BAND_PHIF, i], p[BAND_ALPHA, i])
        e = q[i] - rq[i]
        ed = qd[i] - rqd[i]
        _band(w, i, e, phi, dt, viol, count, run)
        lim = p[O_MAX, i]
        d = z[i] + p[O_C, i] * qd[i]
        dhat[i] = d if abs(d) <= lim else (lim if d > 0.0 else -lim)
        w[W_EPS, i] = e
        w[W_S, i] = 0.0
        w[W_V1, i] = rqdd[i] - p[O_KD, i] * ed - p[O_KP, i] * e
        w[W_V2, i] = 0.0
        w[W_TNN, i] = model[i] - dhat[i]
    if not _finish(w, dmat, n):
        return BAD_OUTPUT
    rhs = w[W_X1]
    for i in range(n):
        tau = w[W_TAU, i]
        if abs(tau) > effort[i]:
            tau = effort[i] if tau > 0.0 else -effort[i]
            w[W_TAU, i] = tau
        rhs[i] = model[i] - tau - dhat[i]
    if fresh:
        x = w[W_X2]
        if _solve(dmat, rhs, x, w):  # a bad sample never corrupts the observer
            for i in range(n):
                c = p[O_C, i]
                lim = p[O_MAX, i]
                zn = z[i] + dt * c * x[i]
                d = zn + c * qd[i]
                if abs(d) > lim:
                    zn = (lim if d > 0.0 else -lim) - c * qd[i]
                z[i] = zn
    return OK
