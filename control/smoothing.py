"""A recorded movement made into an exercise: smoothing, and fitting it into limits.

Teach and replay records the arm at 100 Hz while the therapist guides it; what is saved
is a custom exercise, a clamped C² cubic spline through waypoints
(``control.trajectories.CubicSpline``). Two steps, both exact statements about that
spline:

**1. Smoothing** (:func:`smooth`): per joint, the *smoothing spline* of Reinsch (1967):
among cubic splines with knots every ``knot_spacing`` (0.1 s) that start and end at
rest (q̇ = 0 at both ends), the one that minimises the integrated squared
acceleration ``∫ q̈(t)² dt`` subject to an RMS deviation from the recording of at most
``tolerance`` [rad]. The constrained problem is the penalised least-squares problem
``min Σ (y_i − f(t_i))² + λ ∫ f''²`` with the largest λ whose residual stays within
the tolerance (the residual grows with λ: bisection on log λ). ``f`` is a cubic
B-spline (4-fold end knots); rest at the ends is ``c₀ = c₁`` and ``c_{N−2} = c_{N−1}``
(eliminated); ``∫ f''²`` is exact (``f''`` is a linear spline: the Gram matrix of hat
functions). The waypoints are ``f`` at its knots: the clamped cubic spline through them
*is* ``f`` (the clamped interpolant on those knots is unique), so the saved exercise is
the smoothing spline itself, not an approximation of it. A joint held still becomes a
constant; measurement noise and ripple above a few Hz are what the tolerance removes.

**2. Limits** (:func:`fit_into_limits`): the path scaled per joint into the allowed
range ``[lower + margin, upper − margin]`` where it leaves it (an affine map of the
waypoints, which a cubic spline carries exactly: the same shape), then slowed down by
``k = max(1, peak q̇ / velocity, √(peak q̈ / acceleration))`` (times × k scale q̇ by 1/k
and q̈ by 1/k², exactly). The peaks are exact, not sampled (:func:`extremes`): q̈ is
linear between knots (peak at a knot), q̇ quadratic (peak at a knot or at its vertex),
q cubic (extremes at knots or where q̇ = 0).

May import: ``numpy``, ``scipy`` (sparse B-spline algebra), ``control``'s own modules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.interpolate import BSpline
from scipy.sparse.linalg import spsolve

from .trajectories import CubicSpline, TrajectoryError

__all__ = ["Extremes", "FitIntoLimits", "Smoothed", "extremes", "fit_into_limits", "smooth"]

Vec = npt.NDArray[np.float64]
Mat = npt.NDArray[np.float64]

KNOT_SPACING_S = 0.1
"""Waypoint (knot) spacing of a smoothed recording [s]: human movement has little above
2–3 Hz; a cubic spline on 0.1 s knots carries it."""
LOG_MU = (-10.0, 10.0)
"""Bisection range of log10 of the scale-free smoothing weight μ (λ = μ tr(BᵀB)/tr(P))."""
BISECTIONS = 40


@dataclass(frozen=True)
class Smoothed:
    """Waypoints ``t`` (K+1,) [s] from 0 and ``q`` (K+1, n) [rad]; ``rms`` (n,) [rad]:
    the deviation from the recording actually reached per joint (≤ the tolerance unless
    even the least smoothing cannot reach it: then the least-squares fit's)."""

    t: Vec
    q: Mat
    rms: Vec


def _basis(tau: Vec) -> tuple[Vec, sparse.csr_matrix, sparse.csr_matrix]:
    """Knot vector (4-fold ends), ``E`` (N, N−2): coefficients at rest at both ends
    from free ones, and ``P`` (N, N): ``cᵀ P c = ∫ f''²`` exactly."""
    K = tau.size - 1
    tk = np.r_[[tau[0]] * 3, tau, [tau[-1]] * 3]
    N = K + 3
    # f' (degree 2, knots tk[1:-1]) and f'' (degree 1, knots tk[2:-2]) coefficients
    i1 = np.arange(N - 1)
    w1 = 3.0 / (tk[i1 + 4] - tk[i1 + 1])
    d1 = sparse.csr_matrix((np.r_[-w1, w1], (np.r_[i1, i1], np.r_[i1, i1 + 1])), shape=(N - 1, N))
    t2 = tk[1:-1]
    i2 = np.arange(N - 2)
    w2 = 2.0 / (t2[i2 + 3] - t2[i2 + 1])
    d2 = sparse.csr_matrix(
        (np.r_[-w2, w2], (np.r_[i2, i2], np.r_[i2, i2 + 1])), shape=(N - 2, N - 1)
    )
    a = d2 @ d1  # f'' at the knots tau (the hats' coefficients)
    h = np.diff(tau)
    main = np.r_[h, 0.0] / 3.0 + np.r_[0.0, h] / 3.0
    gram = sparse.diags([h / 6.0, main, h / 6.0], [-1, 0, 1], format="csr")
    penalty = (a.T @ gram @ a).tocsr()
    cols = np.clip(np.arange(N) - 1, 0, N - 3)  # c0 = c1 = z0, c_{N-2} = c_{N-1} = z_{N-3}
    e = sparse.csr_matrix((np.ones(N), (np.arange(N), cols)), shape=(N, N - 2))
    return tk, e, penalty


def smooth(
    t: Vec, q: Mat, tolerance: float, knot_spacing: float = KNOT_SPACING_S, max_knots: int = 2000
) -> Smoothed:
    """The smoothing spline of each joint of the recording ``(t (m,) [s], q (m, n)
    [rad])`` within an RMS ``tolerance`` [rad], at rest at both ends (module docstring).

    Knots every ``knot_spacing`` (more widely if the recording is long: at most
    ``max_knots``). Raises ``TrajectoryError`` for fewer than 2 samples, times not
    increasing, or a negative tolerance."""
    t = np.asarray(t, float).reshape(-1)
    y = np.asarray(q, float)
    if y.ndim == 1:
        y = y[:, None]
    if t.size < 2 or y.shape[0] != t.size:
        raise TrajectoryError(f"a recording needs at least 2 samples, got {t.size}")
    if not (np.isfinite(t).all() and np.isfinite(y).all()):
        raise TrajectoryError("the recording has samples that are not finite")
    if np.any(np.diff(t) <= 0.0):
        raise TrajectoryError("the recording's times must increase strictly")
    if not (math.isfinite(tolerance) and tolerance >= 0.0):
        raise TrajectoryError(f"the tolerance must be >= 0, got {tolerance!r}")
    x = t - t[0]
    duration = float(x[-1])
    intervals = min(max(1, math.ceil(duration / knot_spacing - 1e-9)), max_knots - 1)
    tau = np.linspace(0.0, duration, intervals + 1)
    tk, e, penalty = _basis(tau)
    b = BSpline.design_matrix(np.clip(x, 0.0, duration), tk, 3).tocsr() @ e
    btb = (b.T @ b).tocsc()
    pz = (e.T @ penalty @ e).tocsc()
    scale = float(btb.diagonal().sum() / max(pz.diagonal().sum(), 1e-300))
    at_knots = BSpline.design_matrix(tau, tk, 3).tocsr() @ e
    n = y.shape[1]
    out = np.empty((tau.size, n))
    rms = np.empty(n)
    for j in range(n):
        rhs = b.T @ y[:, j]

        def fit(log_mu: float, rhs: Vec = rhs, j: int = j) -> tuple[Vec, float]:
            z = np.asarray(spsolve(btb + (10.0**log_mu * scale) * pz, rhs), float)
            r = b @ z - y[:, j]
            return z, math.sqrt(float(r @ r) / r.size)

        lo, hi = LOG_MU
        z_lo, r_lo = fit(lo)
        z_hi, r_hi = fit(hi)
        if r_hi <= tolerance:
            z, r = z_hi, r_hi
        elif r_lo > tolerance:
            z, r = z_lo, r_lo
        else:
            for _ in range(BISECTIONS):
                mid = 0.5 * (lo + hi)
                z_mid, r_mid = fit(mid)
                if r_mid <= tolerance:
                    lo, z_lo, r_lo = mid, z_mid, r_mid
                else:
                    hi = mid
            z, r = z_lo, r_lo
        out[:, j] = at_knots @ z
        rms[j] = r
    return Smoothed(tau, out, rms)


@dataclass(frozen=True)
class Extremes:
    """Exact per-joint figures (n,) of a cubic spline: position range [rad], peak |q̇|
    [rad/s] and peak |q̈| [rad/s²]."""

    lower: Vec
    upper: Vec
    speed: Vec
    acceleration: Vec


def extremes(spline: CubicSpline) -> Extremes:
    """The spline's exact range, peak speed and peak acceleration per joint."""
    y, m = spline.points, spline.M
    h = np.diff(spline.knots)[:, None]  # (K, 1)
    yi, yj, mi, mj = y[:-1], y[1:], m[:-1], m[1:]
    # on [0, h]: q = yi + d1 s + d2 s² + d3 s³
    d2 = 0.5 * mi
    d3 = (mj - mi) / (6.0 * h)
    d1 = (yj - yi) / h - h * (2.0 * mi + mj) / 6.0
    v_knots = np.vstack([d1, d1 + 2.0 * d2 * h + 3.0 * d3 * h * h])
    speed = np.abs(v_knots).max(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_v = np.where(d3 != 0.0, -d2 / (3.0 * d3), -1.0)  # the vertex of q̇
    inside = (s_v > 0.0) & (s_v < h)
    v_vertex = np.where(inside, d1 + 2.0 * d2 * s_v + 3.0 * d3 * s_v * s_v, 0.0)
    speed = np.maximum(speed, np.abs(v_vertex).max(axis=0))
    lo, hi = y.min(axis=0), y.max(axis=0)
    # q̇ = 0: 3 d3 s² + 2 d2 s + d1 = 0 (or linear when d3 = 0)
    qa, qb, qc = 3.0 * d3, 2.0 * d2, d1
    disc = qb * qb - 4.0 * qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        cands = [
            np.where(qa != 0.0, (-qb + root) / (2.0 * qa), np.where(qb != 0.0, -qc / qb, -1.0)),
            np.where(qa != 0.0, (-qb - root) / (2.0 * qa), -1.0),
        ]
    for s in cands:
        ok = (disc >= 0.0) & (s > 0.0) & (s < h)
        val = yi + d1 * s + d2 * s * s + d3 * s * s * s
        lo = np.minimum(lo, np.where(ok, val, np.inf).min(axis=0))
        hi = np.maximum(hi, np.where(ok, val, -np.inf).max(axis=0))
    return Extremes(lo, hi, speed, np.abs(m).max(axis=0))


@dataclass(frozen=True)
class FitIntoLimits:
    """The fitted waypoints ``t`` [s], ``q`` [rad]; per joint the amplitude ``scale`` in
    (0, 1], the original range ``[a, b]`` and the fitted one ``[lo, hi]`` [rad]; and the
    ``time_scale`` k ≥ 1 (how many times slower)."""

    t: Vec
    q: Mat
    scale: Vec
    a: Vec
    b: Vec
    lo: Vec
    hi: Vec
    time_scale: float


def fit_into_limits(
    t: Vec,
    q: Mat,
    bc: str,
    lower: Vec,
    upper: Vec,
    velocity: Vec,
    acceleration: Vec,
    margin: float,
) -> FitIntoLimits:
    """Scale and shift the spline through ``(t, q)`` into ``[lower + margin, upper −
    margin]`` (n,) [rad] per joint where it leaves it, then slow it down until its exact
    peak speed and acceleration are within ``velocity`` [rad/s] and ``acceleration``
    [rad/s²] (n,).

    Per joint with range ``[a, b]`` and room ``[L, U]``: ``s = min(1, (U − L) / (b −
    a))``, and the centre moves the least that puts ``[c' − s w/2, c' + s w/2]`` inside
    ``[L, U]``; a joint already inside is not changed. ``q' = c' + s (q − c)`` is exact
    for the spline (it is linear in its values and reproduces constants, for both
    boundary conditions). Raises ``TrajectoryError`` if some joint has no room."""
    room_lo, room_hi = lower + margin, upper - margin
    if np.any(room_hi < room_lo):
        j = int(np.flatnonzero(room_hi < room_lo)[0])
        raise TrajectoryError(
            f"J{j + 1}: the range of motion is narrower than twice the "
            f"{math.degrees(margin):g}° margin: nothing fits"
        )
    q = np.asarray(q, float)
    ext = extremes(CubicSpline(t, q, bc=bc))  # type: ignore[arg-type]
    a, b = ext.lower, ext.upper
    width = b - a
    scale = np.ones_like(a)
    wide = width > room_hi - room_lo
    scale[wide] = (room_hi - room_lo)[wide] / width[wide]
    centre = 0.5 * (a + b)
    half = 0.5 * scale * width
    new_centre = np.clip(centre, room_lo + half, room_hi - half)
    inside = (a >= room_lo) & (b <= room_hi)
    scale[inside], new_centre[inside] = 1.0, centre[inside]
    half[inside] = 0.5 * width[inside]
    q_fit = new_centre + scale * (q - centre)
    k = max(
        1.0,
        float(np.max(scale * ext.speed / velocity)),
        math.sqrt(float(np.max(scale * ext.acceleration / acceleration))),
    )
    return FitIntoLimits(
        np.asarray(t, float) * k,
        q_fit,
        scale,
        a,
        b,
        new_centre - half,
        new_centre + half,
        k,
    )
