"""Every physical number of the plant models, in one place, each with its source tag.

Tags (see ``shared/docs/plant.md``):

- ``seed`` — printed in the seed paper (Table 1, Table 2, eq 48);
- ``R``    — recalled from the ETS-MARSE papers, not confirmed;
- ``E``    — an engineering estimate chosen for this project.

A user with the real tables swaps values here and nothing else changes: the URDF, the
Pinocchio model, the viser scene and the closed forms are all derived from these
dataclasses. ``param_tags(obj)`` lists the tag of every field.

Units are SI throughout (m, kg, kg·m², rad, N·m, rad/s) unless a name says ``_deg``.
This module imports nothing from the project but ``plant.errors``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from .errors import InvalidParameter

__all__ = [
    "DEFAULT_ETS_MARSE",
    "DEFAULT_TWO_LINK",
    "WINTER",
    "EtsMarseParams",
    "LinkParams",
    "TwoLinkParams",
    "WinterSegment",
    "param_tags",
]


def _p(default: Any, tag: str, note: str = "") -> Any:
    """A dataclass field carrying its source tag (``seed``/``R``/``E``) as metadata."""
    return field(default=default, metadata={"tag": tag, "note": note})


def param_tags(obj: Any) -> dict[str, str]:
    """``{field_name: tag}`` for a parameter dataclass (nested link tables flattened)."""
    out: dict[str, str] = {}
    for f in fields(obj):
        out[f.name] = f.metadata.get("tag", "")
    return out


@dataclass(frozen=True)
class LinkParams:
    """One link's mass properties [E], cylinder model.

    ``com_m`` is the distance of the centre of mass from the link's *proximal joint*
    along the segment (the direction is fixed by the kinematic role, see
    ``plant.urdf``). ``inertia_t``/``inertia_a`` are the transverse and axial moments
    about the COM, kg·m².
    """

    mass: float  # [kg]
    com_m: float  # [m] from the proximal joint, along the segment
    inertia_t: float  # [kg·m²] transverse, about the COM
    inertia_a: float  # [kg·m²] axial, about the COM


@dataclass(frozen=True)
class EtsMarseParams:
    """ETS-MARSE 7-DoF exoskeleton (seed Table 1 modified DH + ``plant.md`` estimates).

    Modified DH (Craig): ``T(i-1,i) = Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i) Tz(d_i)``; all
    ``a_{i-1} = 0``. Joint 6 carries the −90° offset of Table 1.
    """

    # --- modified DH table (seed Table 1); lengths are [E] -------------------------
    alpha_deg: tuple[float, ...] = _p((0.0, -90.0, 90.0, -90.0, 90.0, -90.0, -90.0), "seed")
    theta_offset_deg: tuple[float, ...] = _p((0.0, 0.0, 0.0, 0.0, 0.0, -90.0, 0.0), "seed")
    d_s: float = _p(0.0, "E", "shoulder offset along J1; no effect on dynamics")
    d_e: float = _p(0.30, "E", "shoulder→elbow (frame-3 origin is the elbow)")
    d_w: float = _p(0.25, "E", "elbow→wrist (frame-5 origin is the wrist)")
    d_e_range: tuple[float, float] = _p((0.25, 0.35), "E", "upper-arm adjustment range")
    d_w_range: tuple[float, float] = _p((0.20, 0.30), "E", "forearm adjustment range")
    handle_m: float = _p(0.08, "E", "wrist → handle grasp point, along the hand")

    # --- links (plant.md table, [E]); total 10.542 kg (seed Table 2) ----------------
    links: tuple[LinkParams, ...] = _p(
        (
            LinkParams(2.042, 0.05, 0.0035, 0.0035),  # 1: lateral, on the J2 axis
            LinkParams(2.2, 0.10, 0.0061, 0.0040),  # 2: along the upper arm
            LinkParams(2.1, 0.15, 0.0171, 0.0026),  # 3: from the shoulder
            LinkParams(1.7, 0.08, 0.0031, 0.0021),  # 4: along the forearm from the elbow
            LinkParams(1.4, 0.13, 0.0082, 0.0018),  # 5: from the elbow
            LinkParams(0.6, 0.03, 0.0008, 0.0006),  # 6: beyond the wrist
            LinkParams(0.5, 0.08, 0.0010, 0.0006),  # 7: handle, beyond the wrist
        ),
        "E",
    )
    total_mass_kg: float = _p(10.542, "seed", "Table 2; the links must sum to it")

    # --- joint limits, degrees (plant.md) -----------------------------------------
    lower_deg: tuple[float, ...] = _p((-45.0, -30.0, -85.0, 0.0, -85.0, -30.0, -50.0), "E/R")
    upper_deg: tuple[float, ...] = _p((120.0, 140.0, 75.0, 120.0, 85.0, 20.0, 60.0), "E/R")
    limit_tags: tuple[str, ...] = _p(("E", "E", "R", "R", "R", "R", "R"), "meta")

    # --- actuators -----------------------------------------------------------------
    effort_nm: tuple[float, ...] = _p((40.0, 40.0, 20.0, 20.0, 9.0, 9.0, 9.0), "E", "within 9–40")
    velocity_deg_s: tuple[float, ...] = _p((90.0,) * 7, "E", "therapy moves are slow")

    # --- friction: viscous + smooth Coulomb  F = b q̇ + τc tanh(q̇ / v0) --------------
    viscous: tuple[float, ...] = _p((0.5, 0.5, 0.3, 0.3, 0.1, 0.1, 0.1), "E", "N·m·s/rad")
    coulomb: tuple[float, ...] = _p((0.8, 0.8, 0.5, 0.5, 0.2, 0.2, 0.2), "E", "N·m")
    coulomb_v0: float = _p(0.02, "E", "rad/s, tanh smoothing velocity")

    # --- sensors ---------------------------------------------------------------------
    encoder_counts_per_rev: int = _p(2**18, "E", "joint-side resolution after gearing")
    velocity_filter_hz: float = _p(200.0, "E", "first-order low-pass on the difference")

    gravity: float = _p(9.81, "E", "m/s²")

    @property
    def n(self) -> int:
        return 7

    def lower(self) -> tuple[float, ...]:
        return tuple(math.radians(v) for v in self.lower_deg)

    def upper(self) -> tuple[float, ...]:
        return tuple(math.radians(v) for v in self.upper_deg)

    def velocity(self) -> tuple[float, ...]:
        return tuple(math.radians(v) for v in self.velocity_deg_s)

    def fitted(self, upper_arm_m: float | None, forearm_m: float | None) -> EtsMarseParams:
        """Adjust ``d_e``/``d_w`` to a wearer's segment lengths, inside the device range.

        Raises ``InvalidParameter`` naming the range when a length cannot be fitted.
        """
        d_e, d_w = self.d_e, self.d_w
        if upper_arm_m is not None:
            d_e = _in_range("upper-arm length", upper_arm_m, self.d_e_range)
        if forearm_m is not None:
            d_w = _in_range("forearm length", forearm_m, self.d_w_range)
        return replace(self, d_e=d_e, d_w=d_w)


def _in_range(what: str, value: float, rng: tuple[float, float]) -> float:
    lo, hi = rng
    if not (math.isfinite(value) and lo <= value <= hi):
        raise InvalidParameter(
            f"{what} {value!r} m is outside the device's adjustment range [{lo}, {hi}] m"
        )
    return float(value)


@dataclass(frozen=True)
class TwoLinkParams:
    """The seed's planar 2-DoF arm (eqs 47-48), in the vertical plane.

    Angles are measured from the horizontal; gravity acts along −z. One physical set
    reproduces every coefficient of eq 48 (``control.md`` §8): ``h = m2 l1 lc2 = 1.2``,
    ``m2 g lc2 = 11.772``, ``(m1 lc1 + m2 l1) g = 19.62``. ``l2`` only places the
    handle (tip) for kinematics; it does not enter the dynamics.
    """

    l1: float = _p(1.0, "seed", "derived from eq 48")
    m1: float = _p(1.0, "seed", "derived from eq 48")
    lc1: float = _p(0.4, "seed", "derived from eq 48")
    i1: float = _p(0.24, "seed", "about the COM; derived from eq 48")
    m2: float = _p(1.6, "seed", "derived from eq 48")
    lc2: float = _p(0.75, "seed", "derived from eq 48")
    i2: float = _p(0.06, "seed", "about the COM; derived from eq 48")
    l2: float = _p(1.0, "E", "tip distance, kinematics only")
    gravity: float = _p(9.81, "seed")
    lower: tuple[float, float] = _p((-math.pi, -math.pi), "E", "rad; the seed states none")
    upper: tuple[float, float] = _p((math.pi, math.pi), "E", "rad")
    effort_nm: tuple[float, float] = _p((500.0, 500.0), "E", "generous: the seed shows ~200")
    velocity: tuple[float, float] = _p((20.0, 20.0), "E", "rad/s")

    # eq 48 as printed (the "seed-printed" variant keeps these literally)
    printed_d11: tuple[float, float] = _p((2.96, 1.6), "seed", "D11 = a + b cos θ2 (erratum: b)")
    printed_d12: tuple[float, float] = _p((0.96, 1.2), "seed")
    printed_d22: float = _p(0.96, "seed")
    printed_h: float = _p(1.2, "seed", "sin θ2 coefficient of C1, C2")
    printed_g: tuple[float, float] = _p((11.772, 19.62), "seed", "G coefficients")

    @property
    def n(self) -> int:
        return 2


@dataclass(frozen=True)
class WinterSegment:
    """One row of Winter's anthropometric table (fractions of body mass / height)."""

    mass_frac: float  # of body mass M
    length_frac: float  # of height H
    com_frac: float  # COM from the proximal end, of segment length
    gyration_frac: float  # radius of gyration about the COM, of segment length


WINTER: dict[str, WinterSegment] = {
    "upper_arm": WinterSegment(0.028, 0.186, 0.436, 0.322),
    "forearm": WinterSegment(0.016, 0.146, 0.430, 0.303),
    "hand": WinterSegment(0.006, 0.108, 0.506, 0.297),
}
"""Winter, *Biomechanics and Motor Control of Human Movement* (tag ``R``)."""

WINTER_AXIAL_GYRATION_FRAC = 0.10
"""Axial radius of gyration / segment length [E]; Winter tabulates only transverse."""

DEFAULT_ETS_MARSE = EtsMarseParams()
DEFAULT_TWO_LINK = TwoLinkParams()
