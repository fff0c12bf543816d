"""Typed gain configurations of the named controllers, validated early.

One frozen dataclass per law. Per-joint gains are tuples of length n (diagonal
matrices stored as vectors, as in ``control.md``); the defaults are the 7-DoF values
(for the proposed law: the paper's §4.2.2). :func:`default_gains` gives the recorded
defaults for n = 7 and n = 2, and :func:`with_overrides` applies user overrides.

Every field carries its valid range in its metadata; construction raises
:class:`~control.base.InvalidGain` naming the gain and the range on any violation
(negative, NaN, exponent outside its range, wrong length, unknown name).

**Ranges.** Every gain has a finite range (``inf`` is accepted only where it means
"off", and only from Python: JSON carries no infinity), checked at construction and so
at session creation (the API's 422 names the gain, the joint, the value and the range).
The upper bounds follow three rules, written once here and cited in each field's doc:

- *sampled rate* (:data:`RATE_MAX` = 2/dt = 2000 [1/s] at the 1 kHz loop): a gain that
  acts as a rate on the surface or the error (K, Λ of eq 10; β1, β2 of eq 26; λ3, K1..K3
  of eq 50; K1..K3 of eq 49) is bounded by the stability limit of its sampled
  first-order law, ``x[k+1] = (1 − g·dt) x[k]``, which diverges for ``g·dt > 2``.
  Computed torque's error dynamics ``ë = −Kd ė − Kp e`` keep half that margin:
  ``Kd ≤ 1e3 [1/s]`` (``Kd·dt ≤ 1``) and ``Kp ≤ 1e5 [1/s²]`` (ω ≤ 316 rad/s).
  The paper's largest, K = 600, is 0.3 of 2/dt; the 2-DoF tuning's largest × 2 (the
  tuner's top factor) is 400.
- *torque* (the device's largest torque limit, 40 N·m, ``plant`` ETS-MARSE efforts):
  PD gains above :data:`KP_MAX` = 1e5 N·m/rad command the full 40 N·m from an error of
  0.4 mrad (0.02°) and a Kd above 1e3 N·m·s/rad from 0.04 rad/s: a bang-bang law in
  disguise, which the safety layer's torque clip then hides. 1e5 is 8 × the tuner's
  largest (6400 × 2 on the 2-DoF plant).
- *geometry*: the envelope φ0, φf is a tracking-error band [rad], at most π (wider
  than any joint's range); the RBF boxes are within one turn (±2π rad) and ±20 rad/s
  (13 × the device's π/2 rad/s velocity limit). Exponents keep their definitions
  (γ1*, ν1*, α1*, δ2* in (1, 10]; γ2*, ν2*, δ1*, μ in (0, 1)).

Others are stated at the field: β3 (a switching *magnitude*, not a rate) up to 1e4,
enough to dominate an uncompensated gravity load near the settled band
(``R Φ D⁻¹ N ≈ (1/φf)(τg/D) ≈ 100 · 40`` = 4e3, ``control.md`` §4); β4 (the adaptation
rate) up to 10, 33 × the paper's 0.3 and above the probe's divergence at 5 (``control.md``
§7), so a study can still show it; ``w_max`` up to 1e5, 60 × the sessions' projection
radius on the pretrained network (3 · 553 + 1 ≈ 1660).

Every config also carries the *reporting* envelope ``phi0, phif, alpha`` (eq 4): the
proposed law uses it in its transform; the others only report band violations against
it, so "time outside the band" compares like with like.

May import: ``numpy`` and ``control.base``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from .base import InvalidGain

__all__ = [
    "KP_MAX",
    "RATE_MAX",
    "ComputedTorqueDobGains",
    "ComputedTorqueGains",
    "FtsmcGains",
    "FxtsmcGains",
    "GainConfig",
    "NftsmcGains",
    "PdGravityGains",
    "default_gains",
    "gain_ranges",
    "with_overrides",
]

INF = math.inf
DT = 1e-3
"""[s] the control loop's period (1 kHz: sessions and the studies alike)."""
RATE_MAX = 2.0 / DT
"""[1/s] the bound of every rate-like gain (see "Ranges" above)."""
KP_MAX = 1e5
"""[N·m/rad] the bound of a PD's Kp (see "Ranges" above)."""
KD_MAX = 1e3
"""[N·m·s/rad] the bound of a PD's Kd (see "Ranges" above)."""
BETA3_MAX = 1e4
PHI_MAX = math.pi

J7 = tuple[float, ...]


def _m(
    lo: float = -INF,
    hi: float = INF,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    joint: bool = True,
    kind: str = "float",
    choices: tuple[Any, ...] = (),
    optional: bool = False,
    off: float | None = None,
    doc: str = "",
) -> dict[str, Any]:
    """A gain field's metadata: valid range ``lo ≤ (<) x ≤ (<) hi``, kind and meaning.

    ``off`` is one more accepted value outside the range that turns the feature off
    (``inf``: no saturation, no projection)."""
    return dict(
        lo=lo,
        hi=hi,
        lo_open=lo_open,
        hi_open=hi_open,
        joint=joint,
        kind=kind,
        choices=choices,
        optional=optional,
        off=off,
        doc=doc,
    )


def _range_text(m: Mapping[str, Any]) -> str:
    if m["choices"]:
        return "one of " + ", ".join(repr(c) for c in m["choices"])
    lo = ("(" if m["lo_open"] else "[") + (f"{m['lo']:g}" if m["lo"] > -INF else "-inf")
    hi = (f"{m['hi']:g}" if m["hi"] < INF else "inf") + (")" if m["hi_open"] else "]")
    off = f" or {m['off']:g} (off)" if m.get("off") is not None else ""
    return f"{lo}, {hi}{off}"


def _in_range(x: float, m: Mapping[str, Any]) -> bool:
    if math.isnan(x):
        return False
    if m.get("off") is not None and x == m["off"]:
        return True
    lo_ok = x > m["lo"] if m["lo_open"] else x >= m["lo"]
    hi_ok = x < m["hi"] if m["hi_open"] else x <= m["hi"]
    return lo_ok and hi_ok


class GainConfig:
    """Mixin: field validation for the frozen gain dataclasses below."""

    def __post_init__(self) -> None:
        n: int | None = None
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            m = f.metadata
            if not m:
                continue
            v = getattr(self, f.name)
            if v is None and m["optional"]:
                continue
            where = f"{type(self).__name__}.{f.name}"
            if m["choices"]:
                # by type too: 1.0 == True, but a number is not a switch
                if not any(v == c and type(v) is type(c) for c in m["choices"]):
                    raise InvalidGain(f"{where} = {v!r}: must be {_range_text(m)}")
                continue
            vals = v if m["joint"] else (v,)
            if m["joint"]:
                if not isinstance(v, tuple) or len(v) == 0:
                    raise InvalidGain(f"{where} must be a non-empty tuple (one value per joint)")
                if n is None:
                    n = len(v)
                elif len(v) != n:
                    raise InvalidGain(f"{where} has {len(v)} values; the other gains have {n}")
            for i, x in enumerate(vals):
                if isinstance(x, bool) or not isinstance(x, int | float | np.floating | np.integer):
                    raise InvalidGain(f"{where} = {v!r}: not a number")
                if m["kind"] == "int" and float(x) != int(x):
                    raise InvalidGain(f"{where} = {v!r}: must be an integer")
                if not _in_range(float(x), m):
                    at = f"J{i + 1} = {float(x):g} " if m["joint"] else ""
                    raise InvalidGain(
                        f"{where} = {v!r}: {at}must be in {_range_text(m)} ({m['doc']})"
                    )
        self._check()

    def _check(self) -> None:
        """Cross-field constraints (override in a subclass)."""

    def command_limit(self, effort: np.ndarray) -> np.ndarray | None:
        """The per-joint bound [N·m], shape (n,), at which the law saturates its *own*
        command, given the device's ``effort`` limits (n,); ``None``: the law does not
        saturate its command (the plant's actuators still do). A property of the law
        any study can read (``app.robustness`` declares it per law)."""
        return None

    @property
    def n(self) -> int:
        return len(self.phi0)  # type: ignore[attr-defined]

    def _cross(self, name_a: str, name_b: str, what: str) -> None:
        """Require ``a_i > b_i`` for every joint."""
        a, b = getattr(self, name_a), getattr(self, name_b)
        if not all(x > y for x, y in zip(a, b, strict=True)):
            raise InvalidGain(
                f"{type(self).__name__}: need {name_a} > {name_b} ({what}); "
                f"got {name_a}={a!r}, {name_b}={b!r}"
            )


def _j(*v: float) -> J7:
    return tuple(float(x) for x in v)


# shared by every config (each class gets its own Field objects)
_PHI0_D, _PHIF_D, _ALPHA_D = _j(*[0.1] * 7), _j(*[0.01] * 7), _j(*[2.0] * 7)
_PHI0_M = _m(0.0, PHI_MAX, lo_open=True, doc="envelope start φ0 [rad], eq 4; ≤ π: geometry")
_PHIF_M = _m(0.0, PHI_MAX, lo_open=True, doc="envelope floor φf [rad], eq 4; ≤ π: geometry")
_ALPHA_M = _m(0.0, 1e4, lo_open=True, doc="envelope rate α [1/s], eq 4")
_HOLD_M = _m(
    0.0,
    10.0,
    joint=False,
    doc="[s] how long a non-finite sample holds the last finite command before zero",
)


@dataclass(frozen=True)
class FtsmcGains(GainConfig):
    """The composed law: ``rbf-ftsmc-pp`` (eq 37), ``ftsmc-pp`` and ``ftsmc``.

    Defaults (7-DoF): the paper's §4.2.2 gains. ``beta4`` (undefined in the paper) is
    mapped to the per-joint adaptation rate of eq 44: ``L⁻¹ = Γ = β4 / ⟨‖φ‖²⟩`` with
    ``rate_normalise`` (default), so that ``dN̂_i/dt ≈ β4_i s_i`` whatever the network
    layout, or ``Γ = β4`` literally without it (``control.rbf`` says why). ``delta``
    is the band-edge margin of the transform (``control.performance``). ``s_max``
    optionally saturates s where it enters the reaching law and the adaptation (a
    sampled-data safeguard: ``ρ′(s)`` grows without bound for ν1* > 1); ``inf`` = the
    paper's law. The ``rbf_*``, ``adaptation``, ``rate_normalise``, ``sigma_mod`` and
    ``w_max`` fields only matter for ``rbf-ftsmc-pp``. ``sigma_mod = 0``,
    ``w_max = inf`` and ``s_max = inf`` (the law as printed) are the reproduction's
    defaults; sessions should set ``sigma_mod`` and ``w_max`` (see ``control.rbf``).
    The 2-DoF defaults are in ``_TWO_DOF`` (see the comment there).
    """

    k: J7 = field(
        default=_j(100, 100, 100, 150, 500, 400, 600),
        metadata=_m(0.0, RATE_MAX, lo_open=True, doc="K of eq 10 [1/s]; ≤ 2/dt: sampled rate"),
    )
    lam: J7 = field(
        default=_j(45, 45, 45, 35, 20, 20, 10),
        metadata=_m(0.0, RATE_MAX, lo_open=True, doc="Λ of eq 10 [1/s]; ≤ 2/dt: sampled rate"),
    )
    gamma1: J7 = field(
        default=_j(*[1.2] * 7), metadata=_m(1.0, 10.0, lo_open=True, doc="γ1* of eq 11, > 1")
    )
    gamma2: J7 = field(
        default=_j(*[0.6] * 7),
        metadata=_m(0.0, 1.0, lo_open=True, hi_open=True, doc="γ2* of eq 12, in (0, 1)"),
    )
    mu: J7 = field(
        default=_j(*[0.3] * 7),
        metadata=_m(0.0, 1.0, lo_open=True, hi_open=True, doc="μ of eq 25, in (0, 1)"),
    )
    nu1: J7 = field(
        default=_j(*[1.7] * 7), metadata=_m(1.0, 10.0, lo_open=True, doc="ν1* of eq 27, > 1")
    )
    nu2: J7 = field(
        default=_j(*[0.7] * 7),
        metadata=_m(0.0, 1.0, lo_open=True, hi_open=True, doc="ν2* of eq 28, in (0, 1)"),
    )
    beta1: J7 = field(
        default=_j(*[1.0] * 7),
        metadata=_m(0.0, RATE_MAX, lo_open=True, doc="β1 of eq 26 [1/s]; ≤ 2/dt: sampled rate"),
    )
    beta2: J7 = field(
        default=_j(*[1.0] * 7),
        metadata=_m(0.0, RATE_MAX, lo_open=True, doc="β2 of eq 26 [1/s]; ≤ 2/dt: sampled rate"),
    )
    beta3: J7 = field(
        default=_j(*[1.0] * 7),
        metadata=_m(0.0, BETA3_MAX, doc="β3 of eq 26 [1/s]; ≤ 1e4: dominates gravity"),
    )
    beta4: J7 = field(
        default=_j(*[0.3] * 7),
        metadata=_m(0.0, 10.0, doc="adaptation rate Γ of eq 44; ≤ 10: the probe diverged at 5"),
    )
    rate_normalise: bool = field(
        default=True,
        metadata=_m(
            joint=False,
            choices=(True, False),
            doc="Γ_i = β4_i / mean ‖φ_(i)‖² (True) or Γ = β4 (False)",
        ),
    )
    s_max: J7 = field(
        default=_j(*[INF] * 7),
        metadata=_m(
            0.0,
            1e4,
            lo_open=True,
            off=INF,
            doc="|s| saturation where s enters eq 26 and eq 44 (inf = none); |s| ≲ 4e3 "
            "inside the ranges of K and φ",
        ),
    )
    phi0: J7 = field(default=_PHI0_D, metadata=_PHI0_M)
    phif: J7 = field(default=_PHIF_D, metadata=_PHIF_M)
    alpha: J7 = field(default=_ALPHA_D, metadata=_ALPHA_M)
    delta: float = field(
        default=0.05,
        metadata=_m(
            0.0,
            1.0,
            lo_open=True,
            hi_open=True,
            joint=False,
            doc="band clip margin δ: |e/φ| <= 1 - δ in eq 8",
        ),
    )
    adaptation: str = field(
        default="paper",
        metadata=_m(
            joint=False,
            choices=("paper", "lyapunov"),
            doc="eq 44 as printed, or with the RΦD⁻¹ factor restored",
        ),
    )
    sigma_mod: float = field(
        default=0.0, metadata=_m(0.0, 1e4, joint=False, doc="σ-modification rate [1/s]")
    )
    w_max: float = field(
        default=INF,
        metadata=_m(
            0.0,
            1e5,
            lo_open=True,
            joint=False,
            off=INF,
            doc="projection radius of ‖Ŵ‖_F (inf = none); ≤ 1e5: 60 × the sessions' radius",
        ),
    )
    # hardening switches (issue 12; declared deviations from the paper, off by default)
    ed_filter_hz: float = field(
        default=INF,
        metadata=_m(
            0.0,
            500.0,
            lo_open=True,
            joint=False,
            off=INF,
            doc="first-order low-pass on ė inside the law [Hz] (inf = none)",
        ),
    )
    tau_max: J7 = field(
        default=_j(*[INF] * 7),
        metadata=_m(
            0.0,
            1e4,
            lo_open=True,
            off=INF,
            doc="command saturation inside the law [N·m] (inf = none); eq 44 holds still "
            "while any joint saturates",
        ),
    )
    rbf_layout: str = field(
        default="structured",
        metadata=_m(joint=False, choices=("structured", "full"), doc="see control.rbf"),
    )
    rbf_centres: int = field(
        default=128,
        metadata=_m(
            1, 20000, joint=False, kind="int", doc="position centres k_q (structured) or k (full)"
        ),
    )
    rbf_vel_centres: int = field(
        default=5,
        metadata=_m(
            0, 50, joint=False, kind="int", doc="per-joint velocity centres m_v (structured)"
        ),
    )
    rbf_width: float = field(
        default=1.5,
        metadata=_m(0.0, 100.0, lo_open=True, joint=False, doc="σ / mean nearest-centre distance"),
    )
    rbf_qd_box: J7 | None = field(
        default=None,
        metadata=_m(
            0.0,
            20.0,
            lo_open=True,
            optional=True,
            doc="velocity box ±[rad/s] (None: 0.5 × velocity limit); ≤ 20: geometry",
        ),
    )
    rbf_q_lo: J7 | None = field(
        default=None,
        metadata=_m(
            -2 * PHI_MAX, 2 * PHI_MAX, optional=True, doc="position box low [rad] (None: limits)"
        ),
    )
    rbf_q_hi: J7 | None = field(
        default=None,
        metadata=_m(
            -2 * PHI_MAX, 2 * PHI_MAX, optional=True, doc="position box high [rad] (None: limits)"
        ),
    )
    nan_hold_s: float = field(default=0.05, metadata=_HOLD_M)

    def _check(self) -> None:
        self._cross("phi0", "phif", "eq 4: φ0 > φf")

    def command_limit(self, effort: np.ndarray) -> np.ndarray | None:
        """``tau_max`` where finite (the hardening switch); ``None`` when it is off."""
        tau = np.asarray(self.tau_max, dtype=float)
        return tau if np.isfinite(tau).any() else None


@dataclass(frozen=True)
class NftsmcGains(GainConfig):
    """Controller 1 of §4.1, eq 49 (non-singular fast terminal SMC).

    The paper prints no gains (it cites [55]); these are our tuning (``default_gains``
    records the 2-DoF set). ``ed_floor`` is the singularity guard: the factor
    ``|ė|^(1−α2)`` multiplying the reaching terms uses ``max(|ė|, ed_floor)``.
    """

    lam1: J7 = field(
        default=_j(*[1.0] * 7), metadata=_m(0.0, 1e3, doc="λ1 of s̄; ≤ 1e3: 1000 × the default")
    )
    lam2: J7 = field(
        default=_j(*[0.05] * 7),
        metadata=_m(0.0, 1e3, lo_open=True, doc="λ2 of s̄; ≤ 1e3: 5000 × the 2-DoF 0.2"),
    )
    alpha1: J7 = field(
        default=_j(*[2.0] * 7), metadata=_m(1.0, 10.0, lo_open=True, doc="α1* > α2*")
    )
    alpha2: J7 = field(
        default=_j(*[1.5] * 7),
        metadata=_m(1.0, 2.0, lo_open=True, hi_open=True, doc="α2* in (1, 2)"),
    )
    k1: J7 = field(
        default=_j(*[5.0] * 7), metadata=_m(0.0, RATE_MAX, doc="K1 (sig^0.5); ≤ 2/dt: sampled rate")
    )
    k2: J7 = field(
        default=_j(*[5.0] * 7), metadata=_m(0.0, RATE_MAX, doc="K2 (sig^1.5); ≤ 2/dt: sampled rate")
    )
    k3: J7 = field(
        default=_j(*[0.5] * 7), metadata=_m(0.0, RATE_MAX, doc="K3 (sign); ≤ 2/dt: sampled rate")
    )
    ed_floor: J7 = field(
        default=_j(*[1e-3] * 7), metadata=_m(0.0, 1.0, lo_open=True, doc="|ė| floor [rad/s]")
    )
    phi0: J7 = field(default=_PHI0_D, metadata=_PHI0_M)
    phif: J7 = field(default=_PHIF_D, metadata=_PHIF_M)
    alpha: J7 = field(default=_ALPHA_D, metadata=_ALPHA_M)
    nan_hold_s: float = field(default=0.05, metadata=_HOLD_M)

    def _check(self) -> None:
        self._cross("phi0", "phif", "eq 4: φ0 > φf")
        self._cross("alpha1", "alpha2", "eq 49: α2* < α1*")


@dataclass(frozen=True)
class FxtsmcGains(GainConfig):
    """Controller 2 of §4.1, eq 50 (fixed-time SMC), with the ``D θ̈d`` erratum fixed.

    The paper prints no gains (it cites [56]); these are our tuning. ``e_floor`` is
    the singularity guard: ``|e|^(δ1−1)`` uses ``max(|e|, e_floor)``.
    """

    lam1: J7 = field(
        default=_j(*[2.0] * 7), metadata=_m(0.0, RATE_MAX, doc="λ1 (sig^δ1); ≤ 2/dt: sampled rate")
    )
    lam2: J7 = field(
        default=_j(*[2.0] * 7), metadata=_m(0.0, RATE_MAX, doc="λ2 (sig^δ2); ≤ 2/dt: sampled rate")
    )
    lam3: J7 = field(
        default=_j(*[10.0] * 7),
        metadata=_m(0.0, RATE_MAX, doc="λ3 (linear) [1/s]; ≤ 2/dt: sampled rate"),
    )
    delta1: J7 = field(
        default=_j(*[0.5] * 7),
        metadata=_m(0.0, 1.0, lo_open=True, hi_open=True, doc="δ1* in (0, 1)"),
    )
    delta2: J7 = field(default=_j(*[1.5] * 7), metadata=_m(1.0, 10.0, lo_open=True, doc="δ2* > 1"))
    k1: J7 = field(
        default=_j(*[5.0] * 7), metadata=_m(0.0, RATE_MAX, doc="K1 (sig^0.5); ≤ 2/dt: sampled rate")
    )
    k2: J7 = field(
        default=_j(*[5.0] * 7), metadata=_m(0.0, RATE_MAX, doc="K2 (sig^1.5); ≤ 2/dt: sampled rate")
    )
    k3: J7 = field(
        default=_j(*[10.0] * 7),
        metadata=_m(0.0, RATE_MAX, doc="K3 (linear) [1/s]; ≤ 2/dt: sampled rate"),
    )
    e_floor: J7 = field(
        default=_j(*[1e-3] * 7), metadata=_m(0.0, 1.0, lo_open=True, doc="|e| floor [rad]")
    )
    phi0: J7 = field(default=_PHI0_D, metadata=_PHI0_M)
    phif: J7 = field(default=_PHIF_D, metadata=_PHIF_M)
    alpha: J7 = field(default=_ALPHA_D, metadata=_ALPHA_M)
    nan_hold_s: float = field(default=0.05, metadata=_HOLD_M)

    def _check(self) -> None:
        self._cross("phi0", "phif", "eq 4: φ0 > φf")


@dataclass(frozen=True)
class PdGravityGains(GainConfig):
    """PD + gravity compensation: ``τ = −Kp e − Kd ė + G(q)`` (a reference baseline)."""

    kp: J7 = field(
        default=_j(400, 400, 200, 200, 50, 50, 50),
        metadata=_m(0.0, KP_MAX, doc="Kp [N·m/rad]; ≤ 1e5: torque"),
    )
    kd: J7 = field(
        default=_j(20, 20, 10, 10, 2.5, 2.5, 2.5),
        metadata=_m(0.0, KD_MAX, doc="Kd [N·m·s/rad]; ≤ 1e3: torque"),
    )
    phi0: J7 = field(default=_PHI0_D, metadata=_PHI0_M)
    phif: J7 = field(default=_PHIF_D, metadata=_PHIF_M)
    alpha: J7 = field(default=_ALPHA_D, metadata=_ALPHA_M)
    nan_hold_s: float = field(default=0.05, metadata=_HOLD_M)


@dataclass(frozen=True)
class ComputedTorqueGains(GainConfig):
    """Computed torque: ``τ = D(θ̈d − Kd ė − Kp e) + C q̇ + G (+ F)`` (full model).

    Default ``Kp = ω²``, ``Kd = 2ω`` with ω = 20 rad/s (critically damped);
    ``friction`` adds the model's ``F(q̇)``.
    """

    kp: J7 = field(
        default=_j(*[400.0] * 7),
        metadata=_m(0.0, KP_MAX, doc="Kp = ω² [1/s²]; ≤ 1e5: ω ≤ 316 rad/s, ω·dt ≤ 0.32"),
    )
    kd: J7 = field(
        default=_j(*[40.0] * 7),
        metadata=_m(0.0, KD_MAX, doc="Kd = 2ω [1/s]; ≤ 1e3: Kd·dt ≤ 1, sampled rate"),
    )
    friction: bool = field(
        default=True, metadata=_m(joint=False, choices=(True, False), doc="add F(q̇)")
    )
    phi0: J7 = field(default=_PHI0_D, metadata=_PHI0_M)
    phif: J7 = field(default=_PHIF_D, metadata=_PHIF_M)
    alpha: J7 = field(default=_ALPHA_D, metadata=_ALPHA_M)
    nan_hold_s: float = field(default=0.05, metadata=_HOLD_M)


@dataclass(frozen=True)
class ComputedTorqueDobGains(ComputedTorqueGains):
    """Computed torque with a nonlinear disturbance observer (Chen et al. 2000), the
    baseline with integral action: ``τ = D(θ̈d − Kd ė − Kp e) + N − d̂``, ``N = C q̇ + G
    (+ F)``; the observer ``d̂ = z + c∘q̇``, ``ż = c∘D⁻¹(N − τ − d̂)`` gives
    ``d̂' = c∘D⁻¹(d − d̂)`` for the lumped disturbance ``d = D q̈ + N − τ`` (the
    patient's arm, model error, a constant load), so a constant load is cancelled with
    no static error. ``dob_c`` [N·m·s/rad] sets the observer's bandwidth per joint,
    ≈ ``c_i / D_ii`` [rad/s]: the defaults give ≈ 20 rad/s (3 Hz) on the robot's own
    inertia, well above the 0.06-0.5 Hz exercises. The estimate carries ``c∘q̇``
    directly, so velocity noise reaches the torque with gain c: measured on seed-7dof
    with 0.5 mrad encoder noise, 50 rad/s left 1034 band entries, 20 and 10 rad/s none
    (nominal mean IAE 0.0027, 0.0046, 0.010 rad·s); 20 rad/s is the default.
    ``dob_max`` [N·m] bounds |d̂| (a projection: the observer's state never winds up
    past it). Computed torque's gains and the observer's (``dob_c = 0``: computed torque).
    """

    dob_c: J7 = field(
        default=_j(10.0, 12.0, 3.0, 3.0, 0.06, 0.11, 0.084),
        metadata=_m(
            0.0, 1e4, doc="observer gain c [N·m·s/rad]; bandwidth ≈ c/D_ii; 0 = no observer"
        ),
    )
    dob_max: J7 = field(
        default=_j(40.0, 40.0, 20.0, 20.0, 9.0, 9.0, 9.0),
        metadata=_m(0.0, 1e4, doc="bound on |d̂| [N·m] (the device's limits by default)"),
    )

    def command_limit(self, effort: np.ndarray) -> np.ndarray | None:
        """The device's limits: the law clips its command there so that its observer
        sees the torque actually applied (``control._law.ctdob_step``)."""
        return np.asarray(effort, dtype=float)


GAIN_TYPES: dict[str, type[GainConfig]] = {
    "rbf-ftsmc-pp": FtsmcGains,
    "rbf-ftsmc-pp-hardened": FtsmcGains,
    "ftsmc-pp": FtsmcGains,
    "ftsmc": FtsmcGains,
    "nftsmc": NftsmcGains,
    "fxtsmc": FxtsmcGains,
    "pd-gravity": PdGravityGains,
    "computed-torque": ComputedTorqueGains,
    "computed-torque-dob": ComputedTorqueDobGains,
}

# 2-DoF defaults (the paper prints none for its simulation), chosen once by a coarse
# per-law grid (one rule for every law: least IAE on the seed scenario of the time,
# with and without a bounded *step* disturbance, subject to max|τ| <= 200 N·m and
# TV/s <= 1000 N·m/s per joint), and recorded here. The seed scenario has changed
# since (``app.studies``: start at rest at θd(0) + (0.05, −0.05) rad, τp the sinusoid
# (2 sin 2πt, 1 cos 2πt) N·m), and there these defaults do NOT all keep the 200 N·m
# ceiling: on ``exorehab compare --scenario seed-2dof`` the peak |τ| [N·m] (J1, J2) is
# rbf-ftsmc-pp and its hardened preset (303, 74), ftsmc-pp (291, 67), ftsmc (127, 28),
# nftsmc (27, 14), fxtsmc (225, 51), pd-gravity (308, 313), computed-torque and its
# observer variant (128, 28). Each is at t = 0 (nftsmc's J2: 8 N·m at 0.19 s; its 14
# N·m comes later, from τp), the response to the initial offset, the same without τp:
# the sinusoid does not set it. Summed IAE [rad·s] there, with τp: rbf-ftsmc-pp 0.0122
# (0.0110 without). ``exorehab compare --tune`` re-tunes every
# law around these values with one equal-budget procedure (``app.tuning``), under the
# 200 N·m ceiling. The proposed law's gains are shared by its two variants; with them
# T1 (eq 39) = 11.0 s, longer than the 5 s run (the report says so).
_PROPOSED_2DOF: dict[str, Any] = dict(
    k=(200.0, 200.0), lam=(90.0, 90.0), beta1=(0.3, 0.3), beta2=(0.3, 0.3)
)
_TWO_DOF: dict[str, dict[str, Any]] = {
    # 4-D X and real Coriolis at the seed's speeds: the full layout (control.rbf), over
    # the seed trajectory's region (eqs 51-52) with >= 0.5 rad margin
    "rbf-ftsmc-pp": dict(
        _PROPOSED_2DOF,
        rbf_layout="full",
        rbf_centres=256,
        rbf_qd_box=(2.0, 2.0),
        rbf_q_lo=(-0.5, 0.5),
        rbf_q_hi=(2.0, 2.75),
    ),
    "ftsmc-pp": dict(_PROPOSED_2DOF),
    "ftsmc": dict(_PROPOSED_2DOF),
    # the same deviations as on the 7-DoF (HARDENED), at the printed arm's 500 N·m
    "rbf-ftsmc-pp-hardened": dict(
        _PROPOSED_2DOF,
        rbf_layout="full",
        rbf_centres=256,
        rbf_qd_box=(2.0, 2.0),
        rbf_q_lo=(-0.5, 0.5),
        rbf_q_hi=(2.0, 2.75),
        beta4=0.03,
        ed_filter_hz=25.0,
        tau_max=(500.0, 500.0),
        delta=0.5,
    ),
    "nftsmc": dict(lam2=0.2, k1=1.0, k2=1.0, k3=0.0),
    "fxtsmc": dict(lam1=2.0, lam2=2.0, lam3=20.0, k1=5.0, k2=5.0, k3=80.0),
    "pd-gravity": dict(kp=6400.0, kd=80.0),
    "computed-torque": dict(kp=1600.0, kd=80.0),
    # computed torque's 2-DoF gains; the observer at ≈ 20 rad/s on the arm's D_ii
    # (2.3-3.5 and 0.96 kg·m² along the seed trajectory), bounded at the device limits
    "computed-torque-dob": dict(kp=1600.0, kd=80.0, dob_c=(60.0, 19.0), dob_max=(500.0, 500.0)),
}

# The hardened proposed law (issue 12): the paper's gains and four declared deviations,
# each with its own switch (their ablation: ``exorehab study robustness``). Measured with
# app.studies.run_controller on seed-7dof (mean IAE [rad·s], band entries), the paper's
# law → this preset: nominal 6.9e-4, 0 → 4.1e-3, 0 (still under ftsmc-pp's 0.026);
# 5 ms actuator lag 7.6, 624 (diverged) → bounded, 0; 10 ms lag and a 5-period command
# delay bounded, 0; 0.1 mrad encoder noise: chattering 2485 → 255 N·m/s (its own
# noise-free value is 21: the noise reaches τ through e, which no filter here touches).
# - beta4 0.3 → 0.03: eq 44's adaptation acts as an integral action whose joint-space
#   gain grows as 1/φ while the band shrinks (s is in ε units); at 0.3 a 4 ms lag
#   destabilises it, at 0.1 10 ms does, at 0.03 neither 10 ms nor 5 periods of delay.
# - ed_filter_hz 25: a first-order low-pass on ė inside the law (at beta4 0.03:
#   chattering 175 → 21 N·m/s noise-free, mean IAE 4.06e-3 → 4.07e-3 rad·s).
# - tau_max: the command saturated at the device's limits inside the law (the
#   ETS-MARSE estimates of plant/params.py), eq 44 holding still while saturated.
# - delta 0.05 → 0.5: a bound on the prescribed-performance gain Φ⁻¹R⁻¹ near the band
#   edge. Inside |e| < (1 − δ)φ the law is the paper's, sample for sample; beyond it the
#   transform is continued linearly (control.performance), so the authority stays
#   ≥ φκ with κ = δ(2 − δ) = 0.75 instead of 0.0975 and R ≤ 1/(φ²κ) (7.7× smaller at the
#   edge). Without it the three switches above collapse once an error leaves the band:
#   measured (run_one / run_controller, seed-7dof plant), handle error max 95 cm with
#   3 N·m tremor on shoulder flexion, 116 cm with no friction on elbow flexion, 82 cm
#   for population patient P018 (2.9 N·m tremor) on the square; with it 1.0 cm, 0.22 cm
#   and 0.5 cm (the band is still left: those runs still fail the band criterion). A
#   run whose errors stay inside φ/2 is unchanged to the bit: 158 of the robustness
#   study's 180 runs of this law, among them every nominal, 10 ms lag and 5 ms delay
#   run (the 22 others: tremor, friction, 0.5 mrad noise on shoulder flexion).
#   δ = 0.3 still collapsed with 3 N·m tremor (55 cm).
HARDENED: dict[str, Any] = dict(
    beta4=0.03,
    ed_filter_hz=25.0,
    tau_max=(40.0, 40.0, 20.0, 20.0, 9.0, 9.0, 9.0),
    delta=0.5,
)

C = TypeVar("C", bound=GainConfig)


def gain_ranges(cls: type[GainConfig]) -> dict[str, str]:
    """``{gain: "valid range (meaning)"}`` of a config class."""
    return {
        f.name: f"{_range_text(f.metadata)} ({f.metadata['doc']})"
        for f in dataclasses.fields(cls)  # type: ignore[arg-type]
        if f.metadata
    }


def _normalise(cls: type[GainConfig], name: str, value: Any, n: int) -> Any:
    f = {f.name: f for f in dataclasses.fields(cls)}[name]  # type: ignore[arg-type]
    m = f.metadata
    if m["choices"] or not m["joint"]:
        if m["kind"] == "int" and isinstance(value, float) and value.is_integer():
            return int(value)
        return value
    if value is None and m["optional"]:
        return None
    items = value if isinstance(value, list | tuple) else [value]
    if isinstance(value, str | bytes | Mapping) or any(isinstance(x, bool) for x in items):
        raise InvalidGain(f"{cls.__name__}.{name} = {value!r}: not a number")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidGain(f"{cls.__name__}.{name} = {value!r}: not a number") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise InvalidGain(f"{cls.__name__}.{name} has shape {arr.shape}; need a scalar or ({n},)")
    return tuple(float(x) for x in arr)


def with_overrides(gains: C, **overrides: Any) -> C:
    """A copy of ``gains`` with ``overrides`` (scalars broadcast to every joint).

    Unknown names raise :class:`InvalidGain` listing the valid ones.
    """
    cls = type(gains)
    valid = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(overrides) - set(valid))
    if unknown:
        raise InvalidGain(f"unknown gain(s) {unknown} for {cls.__name__}; valid: {valid}")
    n = gains.n
    norm = {k: _normalise(cls, k, v, n) for k, v in overrides.items()}
    return dataclasses.replace(gains, **norm)  # type: ignore[type-var]


def default_gains(name: str, n: int) -> GainConfig:
    """The recorded defaults of controller ``name`` for an n-joint robot (n = 7 or 2)."""
    try:
        cls = GAIN_TYPES[name]
    except KeyError:
        raise InvalidGain(
            f"unknown controller {name!r}; choose one of {list(GAIN_TYPES)}"
        ) from None
    base = cls()
    if n == 7:
        return with_overrides(base, **HARDENED) if name == "rbf-ftsmc-pp-hardened" else base
    if n != 2:
        raise InvalidGain(
            f"no recorded default gains for n = {n} joints (have 7 and 2); "
            "pass every per-joint gain explicitly"
        )
    # shrink every per-joint default to its first two joints, then apply the 2-DoF set
    shrunk: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        v = getattr(base, f.name)
        if f.metadata.get("joint") and isinstance(v, tuple):
            shrunk[f.name] = v[:2]
    g = dataclasses.replace(base, **shrunk)  # type: ignore[type-var]
    return with_overrides(g, **_TWO_DOF[name])
