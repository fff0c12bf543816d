"""The named controllers and their registry.

========================  ==========================================================
name                      law
========================  ==========================================================
``rbf-ftsmc-pp``          the proposed law, eq 37: PP transform × fixed-time surface ×
                          bi-power reaching × RBF compensator (adaptive, eq 44)
``rbf-ftsmc-pp-hardened`` the same law, four declared deviations on (a slower eq 44,
                          ė filtered, τ saturated inside the law, the band-edge gain
                          bounded by a wide δ): ``gains.HARDENED``
``ftsmc-pp``              the same without the RBF: reading (b), ``τ_nn = C q̇ + G``
``ftsmc``                 the same without PP either (ε := e), ``τ_nn = C q̇ + G``
``nftsmc``                Controller 1 of §4.1, eq 49, ``|ė|`` floor
``fxtsmc``                Controller 2 of §4.1, eq 50, ``D θ̈d`` erratum fixed, ``|e|`` floor
``pd-gravity``            ``τ = −Kp e − Kd ė + G``
``computed-torque``       ``τ = D(θ̈d − Kd ė − Kp e) + C q̇ + G (+ F)``
``computed-torque-dob``   the same ``− d̂``, a nonlinear disturbance observer's estimate
                          of the lumped disturbance (integral action; Chen et al. 2000)
========================  ==========================================================

The first three are *one* class, :class:`CompositeController`, configured by a
:class:`LawStructure` (transform on/off × compensator none/model/RBF); the parts are
``control.performance``, ``control.surface``, ``control.reaching`` and ``control.rbf``.

**Reading (b) for the variants without RBF (``control.md`` §7).** The paper never
defines "FTSMC with PP" and "FTSMC" exactly. We keep, in place of the RBF, the
"mathematical expression N" that the RBF "will replace" (§3.2): the nominal robot
model's ``−C q̇ − G`` (so ``τ_nn = C q̇ + G``, friction left to the robust terms), with
no learning; applied identically to both. Why: (1) §3.2 says the RBF estimates and
*replaces* the model's expression, so the variants without it use that expression;
(2) Table 3's variants track (IAE 0.3-2.4 rad·s over 16 s), which reading (a) cannot
do — with the paper's β (β3 = 1) it cannot hold the arm against gravity
(``control.md`` §7); (3) it gives them exactly the model information the baselines of
eqs 49-50 get (``C q̇ + G``), so the comparison is like for like. ``compensator="none"``
(reading (a)) stays available through :class:`LawStructure` for studies.

**Model information.** ``rbf-ftsmc-pp`` uses ``D(q)`` only (plus the RBF);
``ftsmc-pp``/``ftsmc``/``nftsmc``/``fxtsmc`` use ``D, C, G``; ``computed-torque`` and
``computed-torque-dob`` also ``F``. That is part of whether a comparison is fair; the
report must say so.

**Bad data.** A non-finite ``q``/``q̇``/reference (or ``dt``) never reaches the law: the
controller holds the last finite command for ``nan_hold_s`` then commands zero, and
flags ``diag.input_fault``. A non-finite torque (overflow) is treated the same way
(``diag.output_fault``). A repeated ``state.seq`` (stale sample) is flagged and the
RBF does not adapt on it. Band violations are counted (``diag.violations``).

May import: ``numpy``, ``plant``'s public types, and ``control``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from plant import JointCommand, JointState, Robot

from . import _law as L
from .base import Controller, Diagnostics, InvalidGain, RefSample, WeightsMismatch
from .gains import (
    GAIN_TYPES,
    ComputedTorqueDobGains,
    ComputedTorqueGains,
    FtsmcGains,
    FxtsmcGains,
    GainConfig,
    NftsmcGains,
    PdGravityGains,
    default_gains,
    with_overrides,
)
from .rbf import RBFConfig, RBFNetwork, RidgeFit, fit_ridge

__all__ = [
    "CONTROLLER_NAMES",
    "STRUCTURES",
    "BaselineController",
    "CompositeController",
    "LawStructure",
    "make_controller",
    "pretrained_rbf",
    "rbf_config",
    "uses_rbf",
]

Vec = npt.NDArray[np.float64]

CONTROLLER_NAMES = (
    "rbf-ftsmc-pp",
    "rbf-ftsmc-pp-hardened",
    "ftsmc-pp",
    "ftsmc",
    "nftsmc",
    "fxtsmc",
    "pd-gravity",
    "computed-torque",
    "computed-torque-dob",
)


@dataclass(frozen=True)
class LawStructure:
    """Which parts the composed law uses.

    ``transform``: the PP error transform (eqs 4-9) or ε := e; ``compensator``:
    ``"rbf"`` (eq 37, adaptive), ``"model"`` (``C q̇ + G``, reading (b)), ``"none"``.
    """

    transform: bool
    compensator: str

    def __post_init__(self) -> None:
        if self.compensator not in ("rbf", "model", "none"):
            raise InvalidGain(f"compensator {self.compensator!r}: choose rbf, model or none")


STRUCTURES = {
    "rbf-ftsmc-pp": LawStructure(transform=True, compensator="rbf"),
    # the same law with the declared hardening deviations on (control.gains.HARDENED)
    "rbf-ftsmc-pp-hardened": LawStructure(transform=True, compensator="rbf"),
    "ftsmc-pp": LawStructure(transform=True, compensator="model"),
    "ftsmc": LawStructure(transform=False, compensator="model"),
}


class _Base:
    """Shared plumbing: diagnostics, stale/NaN policy, the held command."""

    name: str

    def __init__(self, name: str, robot: Robot, gains: GainConfig) -> None:
        n = robot.n
        if gains.n != n:
            raise InvalidGain(
                f"{name}: gains are for n = {gains.n} joints; robot {robot.name!r} has n = {n}"
            )
        self.name = name
        self.robot = robot
        self.gains = gains
        self.n = n
        self._w = np.zeros((L.workspace_rows(n), n))
        self._diag = Diagnostics(n, self._w[:7])
        self._tau = self._w[L.W_TAU]
        self._last_tau = np.zeros(n)
        self._zeros = np.zeros(n)
        self._hold_s = float(gains.nan_hold_s)  # type: ignore[attr-defined]
        self._held = 0.0
        self._dt_last = 1e-3
        self._last_seq: int | None = None
        self._t0 = 0.0
        self._mass = robot.mass_matrix
        self._bias = robot.dynamics.bias

    @property
    def diag(self) -> Diagnostics:
        return self._diag

    def reset(self, state: JointState) -> None:
        """Restart at ``state``: the envelope's t = 0 is ``state.t``; Ŵ back to its start."""
        self._t0 = float(state.t) if math.isfinite(state.t) else 0.0
        self._diag.clear()
        self._w[:] = 0.0
        self._last_tau[:] = 0.0
        self._held = 0.0
        self._last_seq = None
        self._reset()

    def _reset(self) -> None:
        pass

    def _step(self, t: float, dt: float, q: Vec, qd: Vec, ref: RefSample, fresh: bool) -> int:
        raise NotImplementedError

    def update(self, t: float, dt: float, state: JointState, ref: RefSample) -> JointCommand:
        """One period (see the module docstring for the bad-data policy)."""
        d = self._diag
        d.n_updates += 1
        seq = state.seq
        stale = seq == self._last_seq
        self._last_seq = seq
        d.stale = stale
        if stale:
            d.n_stale += 1
        q, qd = state.q, state.qd
        if not (0.0 < dt < 1.0 and math.isfinite(t)) or not L.all_finite(
            q, qd, ref.q, ref.qd, ref.qdd
        ):
            d.input_fault = True
            d.n_input_faults += 1
            return self._safe(dt)
        self._dt_last = dt
        if self._step(t - self._t0, dt, q, qd, ref, not stale) != L.OK:
            d.output_fault = True
            d.n_output_faults += 1
            return self._safe(dt)
        d.input_fault = False
        d.output_fault = False
        self._held = 0.0
        tau = self._tau.copy()
        self._last_tau[:] = tau
        return JointCommand(tau)

    def _safe(self, dt: float) -> JointCommand:
        """Hold the last finite command for ``nan_hold_s``, then command zero."""
        self._held += dt if 0.0 < dt < 1.0 else self._dt_last
        if self._held <= self._hold_s + 1e-9:  # (round-off of the summed periods)
            return JointCommand(self._last_tau.copy())
        return JointCommand(np.zeros(self.n))


def _smoothing(hz: float, dt: float) -> float:
    """The factor a of ``y ← y + a (x − y)``: a first-order low-pass of ``hz`` sampled
    every ``dt`` (exact for a held input: a = 1 − exp(−2π hz dt)); 1 when ``hz`` is inf."""
    return 1.0 if not math.isfinite(hz) else 1.0 - math.exp(-2.0 * math.pi * hz * dt)


def rbf_config(gains: FtsmcGains) -> RBFConfig:
    """The network layout a :class:`FtsmcGains` asks for."""
    return RBFConfig(
        layout=gains.rbf_layout,
        centres=int(gains.rbf_centres),
        vel_centres=int(gains.rbf_vel_centres),
        width=gains.rbf_width,
        q_lo=gains.rbf_q_lo,
        q_hi=gains.rbf_q_hi,
        qd_box=gains.rbf_qd_box,
    )


class CompositeController(_Base):
    """The composed law (eqs 4-44): transform × surface × reaching × compensator.

    ``structure`` picks the variant (:data:`STRUCTURES`); ``rbf`` is the network for
    ``compensator="rbf"`` (default: built from ``gains``, cold start Ŵ = 0). Its
    weights adapt in place (``self.rbf.weights``); ``reset`` returns them to the
    network's initial weights (zeros, or the offline fit it was given).
    """

    def __init__(
        self,
        name: str,
        robot: Robot,
        gains: FtsmcGains,
        structure: LawStructure,
        rbf: RBFNetwork | None = None,
    ) -> None:
        super().__init__(name, robot, gains)
        self.structure = structure
        n = self.n
        g = gains
        rows = (
            g.k,
            g.lam,
            g.gamma1,
            g.gamma2,
            g.mu,
            g.beta1,
            g.beta2,
            g.beta3,
            g.nu1,
            g.nu2,
            g.phi0,
            g.phif,
            g.alpha,
            (g.delta,) * n,
            g.beta4,
            g.s_max,
            # the ė low-pass's smoothing factor per 1 ms sample (1: none); see _step
            (_smoothing(g.ed_filter_hz, 1e-3),) * n,
            g.tau_max,
        )
        self._p = np.ascontiguousarray(np.array(rows, dtype=np.float64))
        self._ed_hz = float(g.ed_filter_hz)
        self._edf = np.zeros(n)
        self._edf_ready = False
        self._edf_dt = 1e-3
        assert self._p.shape == (L.P_ROWS, n)
        self._pp = bool(structure.transform)
        self._comp = {"none": L.COMP_NONE, "model": L.COMP_MODEL, "rbf": L.COMP_RBF}[
            structure.compensator
        ]
        self._adapt = L.ADAPT_PAPER if g.adaptation == "paper" else L.ADAPT_LYAPUNOV
        if g.beta4 == (0.0,) * n:
            self._adapt = L.ADAPT_OFF
        self._sigma = float(g.sigma_mod)
        self._w_max = float(g.w_max)
        self.rbf: RBFNetwork | None = None
        if self._comp == L.COMP_RBF:
            net = rbf if rbf is not None else RBFNetwork.from_config(rbf_config(g), robot)
            if net.n != n:
                raise WeightsMismatch(f"{name}: RBF network is for n = {net.n}, robot has {n}")
            self.rbf = net
            if g.rate_normalise:
                self._p[L.P_RATE] = np.asarray(g.beta4) / net.mean_feature_energy()
            self._c, self._a, self._wt, self._phi = net.centres, net.coef, net.weights, net._phi
            self._owner = net.owner
        else:
            self._c = self._a = np.zeros((1, 2 * n))
            self._wt = np.zeros((1, n))
            self._phi = np.zeros(1)
            self._owner = np.full(1, -1, np.int64)

    def _reset(self) -> None:
        if self.rbf is not None:
            self.rbf.reset()
        self._edf[:] = 0.0
        self._edf_ready = False

    def _step(self, t: float, dt: float, q: Vec, qd: Vec, ref: RefSample, fresh: bool) -> int:
        model = self._bias(q, qd) if self._comp == L.COMP_MODEL else self._zeros
        d = self._diag
        if dt != self._edf_dt and math.isfinite(self._ed_hz):  # (rare: a new period)
            self._edf_dt = dt
            self._p[L.P_EDF] = _smoothing(self._ed_hz, dt)
        ready = self._edf_ready
        self._edf_ready = True
        return int(
            L.composite_step(
                q,
                qd,
                ref.q,
                ref.qd,
                ref.qdd,
                self._mass(q),
                model,
                self._p,
                self._w,
                d.violation,
                d.violations,
                d.violation_run_s,
                t,
                dt,
                self._pp,
                self._comp,
                self._adapt if fresh else L.ADAPT_OFF,
                self._c,
                self._a,
                self._owner,
                self._wt,
                self._phi,
                self._sigma,
                self._w_max,
                self._edf,
                ready,
            )
        )


class BaselineController(_Base):
    """The comparison laws: ``nftsmc`` (eq 49), ``fxtsmc`` (eq 50), PD + G, CT, CT + DOB."""

    def __init__(self, name: str, robot: Robot, gains: GainConfig) -> None:
        super().__init__(name, robot, gains)
        g: Any = gains
        band = [g.phi0, g.phif, g.alpha]
        self._ct = False
        self._friction = False
        if isinstance(gains, NftsmcGains):
            self._kind = 0
            rows = [*band, g.lam1, g.lam2, g.alpha1, g.alpha2, g.k1, g.k2, g.k3, g.ed_floor]
        elif isinstance(gains, FxtsmcGains):
            self._kind = 1
            rows = [*band, g.lam1, g.lam2, g.lam3, g.delta1, g.delta2, g.k1, g.k2, g.k3, g.e_floor]
        elif isinstance(gains, ComputedTorqueDobGains):
            self._kind = 3
            self._friction = bool(gains.friction)
            rows = [*band, g.kp, g.kd, g.dob_c, g.dob_max]
        elif isinstance(gains, PdGravityGains | ComputedTorqueGains):
            self._kind = 2
            self._ct = isinstance(gains, ComputedTorqueGains)
            self._friction = bool(getattr(gains, "friction", False))
            rows = [*band, g.kp, g.kd]
        else:  # pragma: no cover - guarded by the registry
            raise InvalidGain(f"{name}: no baseline law for {type(gains).__name__}")
        self._p = np.ascontiguousarray(np.array(rows, dtype=np.float64))
        self._gravity = robot.gravity
        self._friction_fn = robot.friction
        self._dummy_d = np.zeros((self.n, self.n))
        self._effort = np.ascontiguousarray(robot.effort, dtype=np.float64)
        self._z = np.zeros(self.n)  # the observer's state (kind 3) [N·m]
        self.dhat = np.zeros(self.n)  # its estimate d̂ [N·m] (read-only outside)

    def _reset(self) -> None:
        self._z[:] = 0.0
        self.dhat[:] = 0.0

    def _step(self, t: float, dt: float, q: Vec, qd: Vec, ref: RefSample, fresh: bool) -> int:
        d = self._diag
        args = (d.violation, d.violations, d.violation_run_s, t, dt)
        if self._kind == 3:
            model = self._bias(q, qd)
            if self._friction:
                model = model + self._friction_fn(qd)
            return int(
                L.ctdob_step(
                    q, qd, ref.q, ref.qd, ref.qdd, self._mass(q), model, self._p, self._w,
                    *args, self._effort, self._z, self.dhat, fresh,
                )
            )  # fmt: skip
        if self._kind == 2:
            if self._ct:
                model = self._bias(q, qd)
                if self._friction:
                    model = model + self._friction_fn(qd)
                dmat = self._mass(q)
            else:
                model, dmat = self._gravity(q), self._dummy_d
            return int(
                L.pd_step(
                    q, qd, ref.q, ref.qd, ref.qdd, dmat, model, self._p, self._w, *args, self._ct
                )
            )
        step = L.nftsmc_step if self._kind == 0 else L.fxtsmc_step
        return int(
            step(
                q,
                qd,
                ref.q,
                ref.qd,
                ref.qdd,
                self._mass(q),
                self._bias(q, qd),
                self._p,
                self._w,
                *args,
            )
        )


def uses_rbf(name: str) -> bool:
    """Whether controller ``name`` carries the RBF compensator (eq 37)."""
    return name in STRUCTURES and STRUCTURES[name].compensator == "rbf"


RBF_LAWS = ", ".join(n for n in STRUCTURES if STRUCTURES[n].compensator == "rbf")


def pretrained_rbf(
    robot: Robot, gains: FtsmcGains | None = None, **fit_kw: Any
) -> tuple[RBFNetwork, RidgeFit]:
    """A network laid out as ``gains`` asks, fitted offline on ``robot``'s N (ridge)."""
    g = gains if gains is not None else default_gains("rbf-ftsmc-pp", robot.n)
    assert isinstance(g, FtsmcGains)
    net = RBFNetwork.from_config(rbf_config(g), robot)
    return net, fit_ridge(net, robot, **fit_kw)


def make_controller(
    name: str,
    robot: Robot,
    *,
    gains: GainConfig | None = None,
    rbf: RBFNetwork | str | os.PathLike[str] | None = None,
    **gain_overrides: Any,
) -> Controller:
    """Build controller ``name`` for ``robot``.

    ``gains``: a full config (default: :func:`~control.gains.default_gains` for
    ``robot.n``), then ``gain_overrides`` (scalars broadcast per joint; unknown names
    and out-of-range values raise :class:`InvalidGain`). ``rbf`` (``rbf-ftsmc-pp``
    only): an :class:`RBFNetwork` (e.g. from :func:`pretrained_rbf`) or a ``.npz``
    path saved by :meth:`RBFNetwork.save`; default a cold-started network.
    """
    if name not in CONTROLLER_NAMES:
        raise InvalidGain(f"unknown controller {name!r}; choose one of {list(CONTROLLER_NAMES)}")
    base = gains if gains is not None else default_gains(name, robot.n)
    if type(base) is not GAIN_TYPES[name]:  # exactly: the observer's gains extend CT's
        raise InvalidGain(f"{name} takes {GAIN_TYPES[name].__name__}, not {type(base).__name__}")
    g = with_overrides(base, **gain_overrides) if gain_overrides else base
    if rbf is not None and not uses_rbf(name):
        raise InvalidGain(f"{name} has no RBF compensator; rbf= is only for {RBF_LAWS}")
    if name in STRUCTURES:
        assert isinstance(g, FtsmcGains)
        net = RBFNetwork.load(rbf, n=robot.n) if isinstance(rbf, str | os.PathLike) else rbf
        return CompositeController(name, robot, g, STRUCTURES[name], net)
    return BaselineController(name, robot, g)
