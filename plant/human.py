"""The patient: profile, Winter's segments as loads, and the human-arm disturbance τp.

The seed treats the human upper limb in passive mode as "an external disturbance"
(§2). Here the patient's arm is (a) extra rigid bodies on links 3, 5 and 7 (Winter's
table from height H and mass M), and (b) torques the simulated plant adds each step:

- spasticity: ``τ = −MAS · b_s · max(|q̇| − v_c, 0) · sign(q̇)`` [E];
- tremor: ``τ = A sin(2π f t + φ)`` on the elbow/forearm/wrist [E];
- voluntary effort: a handle force ``F`` mapped by ``τ = Jᵀ F`` (``plant.md``), either
  set directly or produced toward a target: ``F = sat(k (x* − x), F_max)`` [E].

The controller never sees any of this: only the plant does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .errors import InvalidParameter
from .params import WINTER, WINTER_AXIAL_GYRATION_FRAC, EtsMarseParams
from .robot import BodyLoad
from .urdf import cylinder_inertia, ets_segment_point

__all__ = ["SPASTICITY_B", "HumanArm", "PatientProfile", "human_loads", "winter_segments"]

Vec = npt.NDArray[np.float64]

SPASTICITY_B = np.array([0.0, 0.8, 0.3, 1.0, 0.4, 0.0, 0.3])
"""N·m·s/rad per MAS level, per joint [E]: flexor-dominant joints resist most."""
SPASTICITY_CATCH = 0.3
"""rad/s: the catch velocity above which spastic resistance appears [E]."""
TREMOR_JOINTS = np.array([0.0, 0.0, 0.0, 1.0, 0.6, 0.0, 0.4])
"""Share of the tremor amplitude each joint receives [E]."""


@dataclass(frozen=True)
class PatientProfile:
    """What the plant needs to know about a patient (never shown to the controller).

    Lengths [m], mass [kg]; ``mas_level`` is the Modified Ashworth Scale (0–4, with
    1+ rounded up); tremor amplitude [N·m] at ``tremor_hz`` (4–8 Hz).
    """

    height_m: float = 1.75
    mass_kg: float = 75.0
    arm_side: str = "right"
    upper_arm_m: float | None = None
    forearm_m: float | None = None
    mas_level: int = 0
    tremor_amplitude_nm: float = 0.0
    tremor_hz: float = 6.0

    def __post_init__(self) -> None:
        _check("height_m", self.height_m, 1.0, 2.3)
        _check("mass_kg", self.mass_kg, 25.0, 250.0)
        if self.arm_side not in ("right", "left"):
            raise InvalidParameter(f"arm_side must be 'right' or 'left', not {self.arm_side!r}")
        if not (isinstance(self.mas_level, int) and 0 <= self.mas_level <= 4):
            raise InvalidParameter(f"mas_level must be an integer 0..4, not {self.mas_level!r}")
        _check("tremor_amplitude_nm", self.tremor_amplitude_nm, 0.0, 5.0)
        _check("tremor_hz", self.tremor_hz, 4.0, 8.0)


def _check(name: str, v: float, lo: float, hi: float) -> None:
    if not (math.isfinite(v) and lo <= v <= hi):
        raise InvalidParameter(f"{name} = {v!r} is outside [{lo}, {hi}]")


@dataclass(frozen=True)
class Segment:
    name: str
    mass: float  # [kg]
    length: float  # [m]
    com: float  # [m] from the proximal end
    inertia_t: float  # [kg·m²] about the COM
    inertia_a: float


def winter_segments(p: PatientProfile) -> list[Segment]:
    """Upper arm, forearm, hand from Winter's table; given lengths override H-scaling."""
    given = {"upper_arm": p.upper_arm_m, "forearm": p.forearm_m}
    out = []
    for name, w in WINTER.items():
        length = given.get(name) or w.length_frac * p.height_m
        m = w.mass_frac * p.mass_kg
        out.append(
            Segment(
                name,
                m,
                length,
                w.com_frac * length,
                m * (w.gyration_frac * length) ** 2,
                m * (WINTER_AXIAL_GYRATION_FRAC * length) ** 2,
            )
        )
    return out


def human_loads(params: EtsMarseParams, p: PatientProfile) -> list[BodyLoad]:
    """The patient's segments as loads on links 3 (upper arm), 5 (forearm), 7 (hand).

    Each segment starts at its proximal joint centre (shoulder, elbow, wrist) and
    runs along the device segment, so its COM is ``com`` beyond that joint.
    """
    loads = []
    for seg, joint in zip(winter_segments(p), (3, 5, 7), strict=True):
        point, u = ets_segment_point(params, joint, seg.com)
        loads.append(
            BodyLoad(joint, seg.mass, point, cylinder_inertia(u, seg.inertia_t, seg.inertia_a))
        )
    return loads


class HumanArm:
    """Spasticity, tremor and voluntary handle force as joint torques (n=7)."""

    def __init__(self, profile: PatientProfile, n: int = 7, seed: int = 0) -> None:
        self.profile = profile
        self.n = n
        self._b = profile.mas_level * SPASTICITY_B[:n]
        rng = np.random.default_rng(seed)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, n)
        self._tremor = profile.tremor_amplitude_nm * TREMOR_JOINTS[:n]
        self._w = 2.0 * math.pi * profile.tremor_hz
        self.force: Vec = np.zeros(3)  # [N] voluntary handle force, world frame
        self.target: Vec | None = None  # [m] where the patient tries to move the handle
        self.gain = 150.0  # [N/m] voluntary stiffness toward the target [E]
        self.max_force = 30.0  # [N] voluntary force ceiling [E]
        self.active = bool(self._b.any() or self._tremor.any())

    def set_force(self, force: Vec | None) -> None:
        """Push the handle with a fixed force (3,) [N]; ``None`` relaxes."""
        self.target = None
        self.force = np.zeros(3) if force is None else np.asarray(force, float).copy()

    def set_target(self, target: Vec | None, gain: float = 150.0, max_force: float = 30.0) -> None:
        """Produce voluntary force toward ``target`` (3,) [m]; ``None`` relaxes."""
        self.target = None if target is None else np.asarray(target, float).copy()
        self.gain, self.max_force = gain, max_force
        if target is None:
            self.force = np.zeros(3)

    @property
    def voluntary(self) -> bool:
        return self.target is not None or bool(self.force.any())

    def update_force(self, handle_pos: Vec) -> Vec:
        """The voluntary force (3,) [N] this step, given the handle position."""
        if self.target is not None:
            f = self.gain * (self.target - handle_pos)
            norm = float(np.linalg.norm(f))
            if norm > self.max_force:
                f *= self.max_force / norm
            self.force = f
        return self.force

    def involuntary_torque(self, t: float, qd: Vec) -> Vec:
        """Spasticity + tremor (n,) [N·m] at time ``t`` with joint velocity ``qd``."""
        over = np.maximum(np.abs(qd) - SPASTICITY_CATCH, 0.0)
        return -self._b * over * np.sign(qd) + self._tremor * np.sin(self._w * t + self._phase)
