"""RBF compensator (eqs 33-37, 44): Gaussian features over X = [θ, θ̇], adaptation, ridge fit.

.. math::

    φ_j(X) = \\exp\\left(-\\frac{\\lVert X - c_j \\rVert^2}{2 σ_j^2}\\right)   \\quad (eqs 33, 35)
    \\qquad \\hat N = \\hat W^T φ(X)                                          \\quad (eq 36)

``X`` (2n,) = ``[q (n,) rad, q̇ (n,) rad/s]``, ``φ`` (k,), ``Ŵ`` (k, n), ``N̂`` (n,) [N·m].
The law uses ``τ_nn = −N̂`` (eq 37; the sign cancels eq 3's ``+N``).

**Centres and widths (silent in the paper).** Every coordinate is first normalised to
``[−1, 1]`` over a box: the joint-limit box for q and ``±qd_box`` for q̇ (raw radians
and rad/s are not comparable in eq 35). Two layouts, both of the form of eq 33 (a
feature may ignore coordinates, i.e. have an infinite width along them):

- ``"structured"`` (default): ``k_q`` Gaussians over the n position coordinates,
  shared by every output (centres: a digit-scrambled Halton set over the box; one
  width ``σ = width × mean nearest-centre distance``), plus ``m_v`` one-dimensional
  Gaussians on each joint's velocity that feed *only that joint's* output (evenly
  spaced, σ = their spacing). ``k = k_q + n m_v``; default ``k_q = 128``, ``m_v = 5``,
  ``width = 1.5``, so ``k = 163`` for ETS-MARSE and 138 for the 2-DoF arm. Why:
  ``N = −C q̇ − G − F`` is dominated by ``G(q)`` and the per-joint friction
  ``F_i(q̇_i)``; Coriolis is small at therapy speeds. On ETS-MARSE (uniform states over
  the box, ``|q̇| ≤ 0.785`` rad/s) the ridge fit's held-out RMS error averages
  ~0.37 N·m over the joints with ``k = 163`` (J2: ~1.0 of a 15 N·m RMS), where
  Gaussians over the full 14-D X need ``k = 512`` for ~0.5 N·m: a 14-D box is too big
  to cover. Keeping each velocity feature on its own joint also keeps the adaptation
  of one joint from being driven by the friction features of the six others.
- ``"full"``: ``k`` Gaussians over all 2n coordinates (the paper's literal eq 33),
  scrambled-Halton centres, one width as above. The 2-DoF default (``k = 256``): X
  is only 4-D there, and at the seed's speeds Coriolis (``h sin θ2 θ̇1 θ̇2``, up to
  ~10 N·m) is not additive in q and q̇, which the structured layout cannot represent
  (held-out RMS error 2.9/1.2 N·m structured vs 0.46/0.23 N·m full, on its box).

**Adaptation (eq 44)**, integrated with explicit Euler at the control period:

- ``"paper"``: ``dŴ/dt = φ sᵀ Γ`` (eq 44 as printed);
- ``"lyapunov"``: ``dŴ/dt = φ (D⁻¹ Φ R s)ᵀ Γ``, the law the Lyapunov argument gives
  once the dropped ``RΦD⁻¹`` factor is restored (``control.md`` §5). Its signal is
  ``~1/(D_ii φ)`` times larger (10⁴-10⁵ on the light ETS-MARSE wrist), so it needs a
  rate four to five orders of magnitude smaller; it is not the default.

``Γ = diag(rate)`` (n,), one rate per output joint. The paper writes ``L⁻¹ φ sᵀ`` with
``L`` (k, k) and lists ``β4 = 0.3 I₇`` without defining it; β4 is 7×7, so we read it
as the per-joint rate. How fast ``N̂_i`` moves for a given s is ``Γ_i ‖φ_(i)‖²``, and
``‖φ‖²`` depends on k and σ, which the paper never gives; so by default (gain
``rate_normalise``) ``Γ_i = β4_i / ⟨‖φ_(i)‖²⟩``, the mean over the box of the energy
of the features feeding output i (:meth:`RBFNetwork.mean_feature_energy`): then
``dN̂_i/dt ≈ β4_i s_i`` whatever the layout. With ``Γ = β4`` literally, the stability of
the sampled loop on ETS-MARSE depended on the layout (``‖φ‖²`` from 3 to 75 for
reasonable layouts; diverged above ~5-7 with a patient and realistic sensors); with
the normalisation, every layout tried kept the band, with a margin of ~10× on β4.

Optional robustifications (off in the reproduction, on in sessions): σ-modification
``− σ_mod Ŵ`` and a projection of Ŵ back onto the Frobenius ball ``‖Ŵ‖ ≤ w_max`` after
each step.

**Offline fit** (the paper's "RBF training on the host PC", §4.2.1, silent): sample
states uniformly over the box, compute ``N`` from a robot model, solve ridge least
squares ``(ΦᵀΦ + λ̄ I) Ŵ = Φᵀ N`` per output (over the features feeding it) with
``λ̄ = ridge · tr(ΦᵀΦ)/k``; save/load ``.npz``.

May import: ``numpy``, ``numba``, ``plant``'s public types.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from plant import Robot

from .base import InvalidGain, WeightsMismatch

__all__ = [
    "ADAPTATION_LAWS",
    "LAYOUTS",
    "RBFConfig",
    "RBFNetwork",
    "RidgeFit",
    "adapt_weights",
    "fit_ridge",
    "halton",
    "rbf_features",
    "rbf_predict",
]

Vec = npt.NDArray[np.float64]
Mat = npt.NDArray[np.float64]

LAYOUTS = ("structured", "full")
ADAPTATION_LAWS = ("paper", "lyapunov")
_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79)


# ----------------------------------------------------------------------- kernels
@numba.njit(cache=True, nogil=True)
def rbf_features(q: Vec, qd: Vec, c: Mat, a: Mat, out: Vec) -> None:  # pragma: no cover
    """``out[j] = exp(−Σ_d a[j, d] (X_d − c[j, d])²)``, ``X = [q, q̇]`` (eq 33).

    ``a[j, d] = 1/(2 σ_j² h_d²)`` folds the width and the box normalisation (half-span
    ``h_d``) into one coefficient; ``a = 0`` drops a coordinate from feature j.
    """
    n = q.shape[0]
    for j in range(c.shape[0]):
        acc = 0.0
        for d in range(n):
            aj = a[j, d]
            if aj != 0.0:
                u = q[d] - c[j, d]
                acc += aj * u * u
        for d in range(n):
            aj = a[j, n + d]
            if aj != 0.0:
                u = qd[d] - c[j, n + d]
                acc += aj * u * u
        out[j] = math.exp(-acc)


@numba.njit(cache=True, nogil=True)
def rbf_predict(
    phi: Vec, w: Mat, owner: npt.NDArray[np.int64], out: Vec
) -> None:  # pragma: no cover
    """``out = Ŵᵀ φ`` (eq 36): ``phi`` (k,), ``w`` (k, n), ``out`` (n,).

    ``owner[j] = −1``: feature j feeds every output; ``owner[j] = i``: only output i
    (its other weights are structurally zero).
    """
    for i in range(out.shape[0]):
        out[i] = 0.0
    for j in range(phi.shape[0]):
        pj = phi[j]
        o = owner[j]
        if o >= 0:
            out[o] += w[j, o] * pj
        elif pj > 1e-300:
            for i in range(out.shape[0]):
                out[i] += w[j, i] * pj


@numba.njit(cache=True, nogil=True)
def adapt_weights(
    w: Mat,
    phi: Vec,
    owner: npt.NDArray[np.int64],
    u: Vec,
    rate: Vec,
    dt: float,
    sigma: float,
    w_max: float,
) -> None:  # pragma: no cover
    """One Euler step of ``dŴ/dt = φ uᵀ Γ − σ Ŵ``, then ``‖Ŵ‖_F ≤ w_max`` (if finite).

    ``u`` (n,) is ``s`` ("paper", eq 44) or ``D⁻¹ΦR s`` ("lyapunov"); entries outside a
    feature's ``owner`` stay zero.
    """
    n = u.shape[0]
    g = np.empty(n)
    for i in range(n):
        g[i] = dt * rate[i] * u[i]
    decay = 1.0 - dt * sigma
    norm2 = 0.0
    for j in range(phi.shape[0]):
        pj = phi[j]
        o = owner[j]
        if o >= 0:
            v = w[j, o] * decay + pj * g[o]
            w[j, o] = v
            norm2 += v * v
        else:
            for i in range(n):
                v = w[j, i] * decay + pj * g[i]
                w[j, i] = v
                norm2 += v * v
    if norm2 > w_max * w_max:
        f = w_max / math.sqrt(norm2)
        for j in range(phi.shape[0]):
            for i in range(n):
                w[j, i] *= f


# ----------------------------------------------------------------------- layout
def halton(k: int, d: int, seed: int = 0) -> Mat:
    """``k`` points of a digit-scrambled Halton sequence in ``[0, 1)^d`` (deterministic).

    Each dimension uses the next prime base with a seeded random permutation of the
    non-zero digits (zero fixed), which breaks the correlation of plain Halton in the
    higher dimensions.
    """
    if d > len(_PRIMES):
        raise InvalidGain(f"halton: d = {d} > {len(_PRIMES)} dimensions supported")
    rng = np.random.default_rng(seed)
    out = np.zeros((k, d))
    idx0 = np.arange(1, k + 1)
    for j in range(d):
        b = _PRIMES[j]
        perm = np.concatenate([[0], 1 + rng.permutation(b - 1)])
        idx = idx0.copy()
        f = 1.0 / b
        while np.any(idx > 0):
            out[:, j] += f * perm[idx % b]
            idx //= b
            f /= b
    return out


def _mean_nn(x: Mat) -> float:
    """Mean nearest-neighbour distance of the rows of ``x``."""
    if x.shape[0] < 2:
        return 1.0
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    return float(np.sqrt(d2.min(axis=1)).mean())


@dataclass(frozen=True)
class RBFConfig:
    """How to lay out the network (see the module docstring).

    ``centres``: ``k_q`` ("structured") or ``k`` ("full"); ``vel_centres``: ``m_v`` per
    joint ("structured" only; 0 = none); ``width``: σ as a multiple of the mean
    nearest-centre distance (normalised units); ``q_lo``/``q_hi`` (n,) [rad] and
    ``qd_box`` (n,) [rad/s] the box (``None``: the robot's joint limits and
    ``0.5 ×`` its velocity limits).
    """

    layout: str = "structured"
    centres: int = 128
    vel_centres: int = 5
    width: float = 1.5
    q_lo: tuple[float, ...] | None = None
    q_hi: tuple[float, ...] | None = None
    qd_box: tuple[float, ...] | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise InvalidGain(f"rbf layout {self.layout!r}: choose one of {LAYOUTS}")
        if not 1 <= self.centres <= 20000:
            raise InvalidGain(f"rbf centres = {self.centres!r}: must be in [1, 20000]")
        if not 0 <= self.vel_centres <= 50:
            raise InvalidGain(f"rbf vel_centres = {self.vel_centres!r}: must be in [0, 50]")
        if not (math.isfinite(self.width) and self.width > 0):
            raise InvalidGain(f"rbf width = {self.width!r}: must be finite and > 0")


class RidgeFit(NamedTuple):
    """What :func:`fit_ridge` measured; RMS errors per output joint ``(n,)`` [N·m]."""

    weights: Mat  # (k, n)
    rmse_train: Vec
    rmse_test: Vec
    rms_target: Vec  # RMS of N itself over the test samples (the scale)


class RBFNetwork:
    """Centres ``c`` (k, 2n), coefficients ``a`` (k, 2n), owners (k,), weights ``Ŵ`` (k, n).

    Build with :meth:`from_config` (or :meth:`load`). ``a[j, d] = 1/(2σ_j² h_d²)``:
    eq 33 with the box normalisation folded in (0 = coordinate ignored).
    ``owner[j] = −1``: feature j feeds every output; ``= i``: only output i (the
    structured layout's velocity features), so ``Ŵ[j, i′] ≡ 0`` for ``i′ ≠ i``.
    """

    def __init__(
        self,
        centres: Mat,
        coef: Mat,
        weights: Mat | None,
        lo: Vec,
        hi: Vec,
        layout: str,
        owner: npt.NDArray[np.int64] | None = None,
    ) -> None:
        c = np.ascontiguousarray(centres, dtype=np.float64)
        a = np.ascontiguousarray(coef, dtype=np.float64)
        if c.ndim != 2 or c.shape != a.shape or c.shape[1] % 2 or c.shape[0] < 1:
            raise WeightsMismatch(
                f"centres {c.shape} and coefficients {a.shape} must both be (k, 2n)"
            )
        self.k, d = c.shape
        self.n = d // 2
        own = np.full(self.k, -1, np.int64) if owner is None else np.asarray(owner, np.int64)
        if own.shape != (self.k,) or own.min() < -1 or own.max() >= self.n:
            raise WeightsMismatch(
                f"owner must be ({self.k},) in [-1, {self.n - 1}], got {own.shape}"
            )
        self.owner = np.ascontiguousarray(own)
        self.mask = (own[:, None] < 0) | (own[:, None] == np.arange(self.n)[None, :])  # (k, n)
        self.centres, self.coef = c, a
        self.weights: Mat = np.zeros((self.k, self.n))
        self.initial_weights: Mat = self.weights.copy()
        if weights is not None:
            self.set_weights(weights)
        self.lo = np.asarray(lo, np.float64).copy()
        self.hi = np.asarray(hi, np.float64).copy()
        self.layout = layout
        self._phi = np.zeros(self.k)

    # ------------------------------------------------------------- construction
    @classmethod
    def from_config(cls, cfg: RBFConfig, robot: Robot) -> RBFNetwork:
        """Lay out centres/widths over the box of ``cfg`` (defaults from ``robot``)."""
        n = robot.n
        q_lo = np.asarray(cfg.q_lo if cfg.q_lo is not None else robot.lower, np.float64)
        q_hi = np.asarray(cfg.q_hi if cfg.q_hi is not None else robot.upper, np.float64)
        vb = np.asarray(
            cfg.qd_box if cfg.qd_box is not None else 0.5 * robot.velocity_limit, np.float64
        )
        for name, v in (("q_lo", q_lo), ("q_hi", q_hi), ("qd_box", vb)):
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise InvalidGain(f"rbf {name} must be {n} finite values, got {v.tolist()}")
        if not np.all(q_hi > q_lo) or not np.all(vb > 0):
            raise InvalidGain("rbf box: need q_hi > q_lo and qd_box > 0 per joint")
        lo, hi = np.r_[q_lo, -vb], np.r_[q_hi, vb]
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        d = 2 * n
        if cfg.layout == "full":
            k = cfg.centres
            cnorm = 2.0 * halton(k, d, cfg.seed) - 1.0
            s2 = np.full((k, d), cfg.width * _mean_nn(cnorm))
            mask = np.ones((k, d), dtype=bool)
            owner = np.full(k, -1, np.int64)
        else:
            kq, mv = cfg.centres, cfg.vel_centres
            cq = 2.0 * halton(kq, n, cfg.seed) - 1.0
            k = kq + n * mv
            cnorm = np.zeros((k, d))
            s2 = np.ones((k, d))
            mask = np.zeros((k, d), dtype=bool)
            owner = np.full(k, -1, np.int64)
            cnorm[:kq, :n] = cq
            s2[:kq, :n] = cfg.width * _mean_nn(cq)
            mask[:kq, :n] = True
            if mv:
                grid = np.linspace(-1.0, 1.0, mv) if mv > 1 else np.zeros(1)
                sv = 2.0 / (mv - 1) if mv > 1 else 1.0
                for i in range(n):
                    rows = slice(kq + i * mv, kq + (i + 1) * mv)
                    cnorm[rows, n + i] = grid
                    s2[rows, n + i] = sv
                    mask[rows, n + i] = True
                    owner[rows] = i
        centres = mid + half * cnorm
        coef = np.where(mask, 1.0 / (2.0 * s2**2 * half**2), 0.0)
        return cls(centres, coef, None, lo, hi, cfg.layout, owner)

    # ------------------------------------------------------------- evaluation
    def features(self, q: Vec, qd: Vec) -> Vec:
        """``φ(X)`` (k,) (eq 33), a fresh array."""
        out = np.empty(self.k)
        rbf_features(
            np.ascontiguousarray(q, np.float64),
            np.ascontiguousarray(qd, np.float64),
            self.centres,
            self.coef,
            out,
        )
        return out

    def features_batch(self, q: Mat, qd: Mat) -> Mat:
        """``φ`` for many states: ``q``, ``qd`` (m, n) → (m, k)."""
        out = np.empty((q.shape[0], self.k))
        for i in range(0, q.shape[0], 256):
            x = np.hstack([q[i : i + 256], qd[i : i + 256]])
            d2 = np.einsum("jd,mjd->mj", self.coef, (x[:, None, :] - self.centres[None]) ** 2)
            out[i : i + 256] = np.exp(-d2)
        return out

    def __call__(self, q: Vec, qd: Vec) -> Vec:
        """``N̂(q, q̇) = Ŵᵀ φ`` (eq 36) (n,) [N·m]."""
        return self.weights.T @ self.features(q, qd)

    def reset(self) -> None:
        """Back to the weights it was built or loaded with (cold start: zeros)."""
        self.weights[:] = self.initial_weights

    def set_weights(self, w: Mat) -> None:
        """Replace the weights (and what :meth:`reset` returns to); masked entries → 0."""
        w = np.asarray(w, np.float64)
        if w.shape != (self.k, self.n):
            raise WeightsMismatch(
                f"weights have shape {w.shape}; this network needs ({self.k}, {self.n}) "
                f"(k = {self.k} centres, n = {self.n} joints)"
            )
        if not np.all(np.isfinite(w)):
            raise WeightsMismatch("weights must be finite")
        self.weights[:] = np.where(self.mask, w, 0.0)
        self.initial_weights = self.weights.copy()

    @property
    def nbytes(self) -> int:
        """Memory of the per-step arrays (centres, coefficients, weights, φ) [bytes]."""
        return int(
            self.centres.nbytes
            + self.coef.nbytes
            + self.weights.nbytes
            + self._phi.nbytes
            + self.owner.nbytes
        )

    def mean_feature_energy(self, samples: int = 2000, seed: int = 0) -> Vec:
        """Mean over the box of ``Σ_j φ_j²`` feeding each output (n,).

        The "paper" adaptation's effective rate on joint i is ``Γ_i`` times this.
        """
        rng = np.random.default_rng(seed)
        x = rng.uniform(self.lo, self.hi, size=(samples, 2 * self.n))
        p2 = self.features_batch(x[:, : self.n], x[:, self.n :]) ** 2
        return np.asarray((p2 @ self.mask).mean(axis=0))

    # ------------------------------------------------------------- storage
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write centres, coefficients, owners, weights and box to ``path`` (``.npz``)."""
        np.savez(
            path,
            centres=self.centres,
            coef=self.coef,
            weights=self.weights,
            owner=self.owner,
            lo=self.lo,
            hi=self.hi,
            layout=np.array(self.layout),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str], n: int | None = None) -> RBFNetwork:
        """Read a network saved by :meth:`save`; ``n`` checks the joint count.

        Raises :class:`WeightsMismatch` naming the shapes when they disagree.
        """
        with np.load(path, allow_pickle=False) as z:
            missing = {"centres", "coef", "weights", "lo", "hi"} - set(z.files)
            if missing:
                raise WeightsMismatch(
                    f"{path}: not an RBF network file (missing {sorted(missing)})"
                )
            c, w = z["centres"], z["weights"]
            if n is not None and (c.ndim != 2 or c.shape[1] != 2 * n or w.shape[-1] != n):
                raise WeightsMismatch(
                    f"{path}: centres {c.shape} and weights {w.shape} are for "
                    f"n = {c.shape[-1] // 2} joints; the robot has n = {n} "
                    f"(need centres (k, {2 * n}) and weights (k, {n}))"
                )
            if z["lo"].shape != (c.shape[-1],) or z["hi"].shape != (c.shape[-1],):
                raise WeightsMismatch(
                    f"{path}: box lo/hi {z['lo'].shape} do not match X of {c.shape[-1]}"
                )
            return cls(
                c,
                z["coef"],
                w,
                z["lo"],
                z["hi"],
                str(z["layout"]) if "layout" in z.files else "full",
                z["owner"] if "owner" in z.files else None,
            )


def fit_ridge(
    net: RBFNetwork,
    robot: Robot | None = None,
    *,
    samples: int = 20000,
    ridge: float = 1e-6,
    seed: int = 0,
    target: Callable[[Vec, Vec], Vec] | None = None,
    test_samples: int = 2000,
    states: tuple[Mat, Mat] | None = None,
) -> RidgeFit:
    """Fit ``Ŵ`` offline by ridge least squares on ``N`` and store it in ``net``.

    States are drawn uniformly over the network's box (seeded), or given as
    ``states = (q (m, n), qd (m, n))``. ``target(q, qd)`` defaults to
    ``robot.nonlinear`` (eq 3's ``N = −Cq̇ − G − F`` of the device model). Each output
    joint is solved over the features that feed it. The fitted weights become the
    network's (and its :meth:`~RBFNetwork.reset` point).
    """
    if target is None:
        if robot is None:
            raise InvalidGain("fit_ridge needs a robot or a target function")
        target = robot.nonlinear
    if not (math.isfinite(ridge) and ridge >= 0):
        raise InvalidGain(f"ridge = {ridge!r}: must be finite and >= 0")
    rng = np.random.default_rng(seed)
    n = net.n

    def draw(m: int) -> tuple[Mat, Mat]:
        x = rng.uniform(net.lo, net.hi, size=(m, 2 * n))
        return x[:, :n], x[:, n:]

    q, qd = states if states is not None else draw(samples)
    qt, qdt = draw(test_samples)
    y = np.array([target(a, b) for a, b in zip(q, qd, strict=True)])
    yt = np.array([target(a, b) for a, b in zip(qt, qdt, strict=True)])
    p = net.features_batch(q, qd)
    pt = net.features_batch(qt, qdt)
    g = p.T @ p
    py = p.T @ y
    w = np.zeros((net.k, n))
    for i in range(n):
        m = net.mask[:, i]
        gi = g[np.ix_(m, m)]
        lam = ridge * float(np.trace(gi)) / int(m.sum())
        w[m, i] = np.linalg.solve(gi + lam * np.eye(int(m.sum())), py[m, i])
    net.set_weights(w)
    rmse = np.sqrt(((p @ w - y) ** 2).mean(axis=0))
    rmse_t = np.sqrt(((pt @ w - yt) ** 2).mean(axis=0))
    return RidgeFit(net.weights.copy(), rmse, rmse_t, np.sqrt((yt**2).mean(axis=0)))
