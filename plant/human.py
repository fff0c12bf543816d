"""The patient: profile, Winter's segments as loads, and the human-arm disturbance τp.

The seed treats the human upper limb in passive mode as "an external disturbance"
(§2). Here the patient's arm is (a) extra rigid bodies on links 3, 5 and 7 (Winter's
table from height H and mass M), and (b) torques the simulated plant adds each step:

- spasticity: ``τ = −MAS · b_s · max(|q̇| − v_c, 0) · sign(q̇)`` [E];
- tremor: ``τ = A sin(2π f t + φ)`` on the elbow/forearm/wrist [E];
- voluntary effort: a handle force ``F`` mapped by ``τ = Jᵀ F`` (``plant.md``), either
  set directly or produced toward a target: ``F = sat(k (x* − x), F_max)`` [E];
- voluntary *motion* (:class:`VoluntaryMotion`, for assessments): joint torques that
  move one joint toward the end of the patient's true range with a bounded drive,
  hold the others and the arm's own weight, and a tissue resistance past that range;
  for the passive and strength assessments, :class:`RelaxedPatient` (no voluntary
  torque; :class:`TissueParams`, the resistance past the true *passive* range) and
  :class:`IsometricEffort` (a maximal push on one joint, :data:`ISOMETRIC_MAX_TORQUE`).

And *following an exercise* (:class:`ExerciseFollowing`, for therapy sessions): a handle
force toward the exercise's next pose, as far as the patient's ``capability`` and true
range allow (the handle's sensor measures it, as the active and assistive modes need).

And the therapist (:class:`TherapistHand`, for teach and replay): a hand that guides the
patient's arm along a demonstration path, holding the arm's weight as it does.

The controller never sees any of this: only the plant does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from .errors import InvalidParameter
from .params import WINTER, WINTER_AXIAL_GYRATION_FRAC, EtsMarseParams
from .robot import BodyLoad
from .urdf import cylinder_inertia, ets_segment_point

__all__ = [
    "ISOMETRIC_MAX_TORQUE",
    "PASSIVE_ROM_DEG",
    "SPASTICITY_B",
    "THERAPIST_MAX_TORQUE",
    "TRUE_ROM_DEG",
    "VOLUNTARY_MAX_TORQUE",
    "ExerciseFollowing",
    "HumanArm",
    "IsometricEffort",
    "PatientProfile",
    "RelaxedPatient",
    "TherapistHand",
    "TissueParams",
    "VoluntaryMotion",
    "VoluntaryParams",
    "human_loads",
    "winter_segments",
]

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


class MotionModel(Protocol):
    """What the plant asks of a patient's joint-torque model (``HumanArm.motion``):
    :class:`VoluntaryMotion`, :class:`RelaxedPatient`, :class:`IsometricEffort`."""

    relaxed: bool

    def instruct(self, q: Vec, joint: int | None, direction: int) -> None: ...

    def torque(self, q: Vec, qd: Vec, own_gravity: Vec) -> Vec: ...


class HumanArm:
    """Spasticity, tremor and voluntary handle force as joint torques (n=7); and, when
    :attr:`motion` is set, the voluntary motion of :class:`VoluntaryMotion`."""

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
        self.motion: MotionModel | None = None  # voluntary joint motion (assessments)
        self.follow: ExerciseFollowing | None = None  # doing the exercise (sessions)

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
        return self.follow is not None or self.target is not None or bool(self.force.any())

    def update_force(self, handle_pos: Vec, q: Vec | None = None, qd: Vec | None = None) -> Vec:
        """The voluntary force (3,) [N] this step, given the handle position (and the
        joint positions ``q`` [rad] and velocities ``qd`` [rad/s], which :attr:`follow`
        needs)."""
        if self.follow is not None and q is not None:
            self.force = self.follow.force(q, np.zeros_like(q) if qd is None else qd, handle_pos)
        elif self.target is not None:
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


TRUE_ROM_DEG = (
    (-30.0, 100.0),
    (-20.0, 120.0),
    (-60.0, 55.0),
    (5.0, 105.0),
    (-70.0, 70.0),
    (-20.0, 15.0),
    (-40.0, 50.0),
)
"""The simulated patient's default *true* active range per joint, J1–J7 [deg] [E]: a
moderately limited adult, every end at least 5° inside the device's limits
(``plant.md``), so the device never hides where the patient stops."""
VOLUNTARY_MAX_TORQUE = (8.0, 8.0, 4.0, 4.0, 1.5, 1.5, 1.5)
"""The largest voluntary torque per joint [N·m] beyond holding the arm's own weight [E]
(well under the device's 40/20/9 N·m)."""


@dataclass(frozen=True)
class VoluntaryParams:
    """The voluntary-motion model's parameters (all [E]); arrays (n,) per joint.

    ``lower``, ``upper`` [rad]: the patient's true range; ``max_torque`` [N·m]: the
    bound on the voluntary drive; ``kp`` [N·m/rad], ``kd`` [N·m·s/rad]: the drive's
    stiffness and damping toward its aim; ``overshoot`` [rad]: how far past the end of
    their range the patient aims ("as far as you can"); ``end_feel`` [rad]: how far
    past the true range the full drive reaches, which sets the passive resistance past
    the range (ligaments, capsule, antagonists: there whether or not the patient
    moves), ``tissue_k = max_torque / end_feel`` per joint [N·m/rad] (a strong joint's
    end is as firm, for its strength, as a weak one's); ``tissue_c`` [N·m·s/rad]: its damping.
    """

    lower: Vec
    upper: Vec
    max_torque: Vec
    kp: float = 30.0
    kd: float = 1.5
    overshoot: float = math.radians(15.0)
    end_feel: float = math.radians(1.5)
    tissue_c: float = 1.0

    @classmethod
    def default(cls, n: int = 7) -> VoluntaryParams:
        """:data:`TRUE_ROM_DEG` and :data:`VOLUNTARY_MAX_TORQUE` (first ``n`` joints)."""
        rom = np.radians(np.array(TRUE_ROM_DEG[:n], dtype=float))
        return cls(rom[:, 0].copy(), rom[:, 1].copy(), np.array(VOLUNTARY_MAX_TORQUE[:n]))

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        mx = np.asarray(self.max_torque, float)
        if not (lo.shape == hi.shape == mx.shape and lo.ndim == 1):
            raise InvalidParameter("lower, upper and max_torque must be (n,) arrays")
        if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo < hi).all()):
            raise InvalidParameter("the true range needs finite lower < upper on every joint")
        if not (np.isfinite(mx).all() and (mx >= 0).all()):
            raise InvalidParameter("max_torque must be finite and >= 0")
        for name in ("kp", "kd", "overshoot", "tissue_c"):
            _check(name, getattr(self, name), 0.0, 1e4)
        _check("end_feel", self.end_feel, 1e-4, 1.0)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "max_torque", mx)

    @property
    def tissue_k(self) -> Vec:
        """The resistance past the true range (n,) [N·m/rad]."""
        k: Vec = self.max_torque / self.end_feel
        return k


class VoluntaryMotion:
    """The simulated patient moving on instruction (an assessment's "move as far as you
        can"), and resisting past their true range. Joint torques (n,) [N·m] on the arm::

            τ = G_p(q)                                            (holds their own arm)
              + sat(kp (q* − q) − kd q̇, ±max_torque)              (drive, per joint)
              − tissue_k (q − upper)₊ + tissue_k (lower − q)₊ − tissue_c q̇ [outside]

        ``G_p`` is the gravity torque of the patient's own segments (a person holds their
        arm up without thinking; the plant passes it in). The aim ``q*``: for the
        instructed joint moving ``+1`` it is ``upper + overshoot``, for ``−1``
        ``lower − overshoot``; every other joint (and every joint with no instruction) aims
        at the posture it had when the instruction was given, inside their range (a patient
    holds a joint at the end of their range, not past it). The drive is bounded, so past
    the true range the tissue wins: the arm comes to rest at most ``end_feel`` (1.5°)
    past the end, against a robot that yields to it. ``relaxed`` (the default) switches
    the drive and ``G_p`` off (the patient lets the robot carry their arm); the tissue
    resistance always acts.
    """

    def __init__(self, params: VoluntaryParams) -> None:
        self.p = params
        self.n = params.lower.size
        self._k = params.tissue_k  # (n,) [N·m/rad]
        self.joint: int | None = None  # the instructed joint (0-based)
        self.direction = 0  # +1 toward upper, -1 toward lower, 0 hold
        self.relaxed = True
        self._aim = np.zeros(self.n)  # [rad]

    def instruct(self, q: Vec, joint: int | None, direction: int) -> None:
        """From now on: move ``joint`` toward its upper (``+1``) or lower (``−1``) end,
        or hold (``0``); every other joint holds the current posture ``q`` (n,) [rad]."""
        if direction not in (-1, 0, 1):
            raise InvalidParameter(f"direction must be -1, 0 or +1, not {direction!r}")
        if joint is not None and not 0 <= joint < self.n:
            raise InvalidParameter(f"joint must be 0..{self.n - 1}, not {joint!r}")
        np.clip(q, self.p.lower, self.p.upper, out=self._aim)
        self.joint, self.direction, self.relaxed = joint, direction, False
        if joint is not None and direction:
            p = self.p
            self._aim[joint] = (
                p.upper[joint] + p.overshoot if direction > 0 else p.lower[joint] - p.overshoot
            )

    def relax(self) -> None:
        """No more drive (the robot carries the arm); the tissue still resists."""
        self.relaxed, self.joint, self.direction = True, None, 0

    def torque(self, q: Vec, qd: Vec, own_gravity: Vec) -> Vec:
        """The patient's torque (n,) [N·m] at ``q`` [rad], ``qd`` [rad/s]; ``own_gravity``
        (n,) [N·m] is ``G_p(q)`` (only used when not relaxed)."""
        p = self.p
        over = np.maximum(q - p.upper, 0.0)
        under = np.maximum(p.lower - q, 0.0)
        tau = self._k * (under - over) - p.tissue_c * qd * ((over > 0) | (under > 0))
        if not self.relaxed:
            drive = np.clip(p.kp * (self._aim - q) - p.kd * qd, -p.max_torque, p.max_torque)
            tau += drive + own_gravity
        return tau


PASSIVE_ROM_DEG = (
    (-38.0, 110.0),
    (-25.0, 130.0),
    (-72.0, 65.0),
    (5.0, 112.0),
    (-78.0, 78.0),
    (-25.0, 15.0),
    (-45.0, 55.0),
)
"""The simulated patient's default *true passive* range per joint, J1–J7 [deg] [E]:
:data:`TRUE_ROM_DEG` widened by 0–12° on each end (a passive range is at least the
active one), every end at least 4° inside the device's limits, so a passive
assessment's sweep meets the patient before the device."""
ISOMETRIC_MAX_TORQUE = (
    (10.0, 12.0),
    (9.0, 14.0),
    (6.0, 7.0),
    (8.0, 12.0),
    (2.0, 2.5),
    (2.5, 2.5),
    (3.0, 4.0),
)
"""The simulated patient's maximum voluntary isometric torque per joint, J1–J7, as
(toward the lower end, toward the upper end) [N·m] [E]: a hemiparetic adult, about a
fifth of a healthy adult's (elbow flexion ≈ 60 N·m healthy [E]), flexion stronger than
extension; each with the arm's own weight under the device's torque limits (40/40/20/
20/9/9/9 N·m), so the robot can hold the joint still against it. Larger than
:data:`VOLUNTARY_MAX_TORQUE`, the effort the patient puts into *moving*."""


@dataclass(frozen=True)
class TissueParams:
    """The passive tissues of a relaxed arm (all [E]); arrays (n,) per joint.

    ``lower``, ``upper`` [rad]: the true passive range — the angles where the slack of
    the tissues (capsule, ligaments, stretched antagonists) is taken up; ``k``
    [N·m/rad]: the stiffness past them; ``c`` [N·m·s/rad]: the damping there.
    """

    lower: Vec
    upper: Vec
    k: Vec
    c: float = 1.0

    @classmethod
    def default(cls, n: int = 7) -> TissueParams:
        """:data:`PASSIVE_ROM_DEG`, with the end feel of :class:`VoluntaryParams`
        (``tissue_k``: the joint's moving effort reached 1.5° past the end)."""
        rom = np.radians(np.array(PASSIVE_ROM_DEG[:n], dtype=float))
        return cls(rom[:, 0].copy(), rom[:, 1].copy(), VoluntaryParams.default(n).tissue_k)

    def __post_init__(self) -> None:
        lo, hi, k = (np.asarray(v, float) for v in (self.lower, self.upper, self.k))
        if not (lo.shape == hi.shape == k.shape and lo.ndim == 1):
            raise InvalidParameter("lower, upper and k must be (n,) arrays")
        if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo < hi).all()):
            raise InvalidParameter("the passive range needs finite lower < upper on every joint")
        if not (np.isfinite(k).all() and (k > 0).all()):
            raise InvalidParameter("k must be finite and > 0")
        _check("c", self.c, 0.0, 1e4)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "k", k)

    def torque(self, q: Vec, qd: Vec) -> Vec:
        """The tissues' resistance (n,) [N·m]: zero inside the passive range, a spring
        and damper past it, always against the stretch."""
        over = np.maximum(q - self.upper, 0.0)
        under = np.maximum(self.lower - q, 0.0)
        out: Vec = self.k * (under - over) - self.c * qd * ((over > 0) | (under > 0))
        return out


class RelaxedPatient:
    """A relaxed patient for a passive range-of-motion assessment (``plant.human.
    HumanArm.motion``): no voluntary torque at all, whatever the instruction (the
    instruction of a passive assessment *is* "relax"); only the passive tissues
    (:class:`TissueParams`) resist past the true passive range. The arm's weight is the
    plant's (the robot carries it)."""

    relaxed = True

    def __init__(self, tissue: TissueParams) -> None:
        self.tissue = tissue
        self.n = tissue.lower.size

    def instruct(self, q: Vec, joint: int | None, direction: int) -> None:
        """Told anything, a relaxed patient stays relaxed."""

    def relax(self) -> None:
        """Already relaxed."""

    def torque(self, q: Vec, qd: Vec, own_gravity: Vec) -> Vec:
        """The tissues' torque (n,) [N·m] (``own_gravity`` unused)."""
        return self.tissue.torque(q, qd)


class IsometricEffort:
    """The simulated patient of an isometric strength assessment (``HumanArm.motion``).

    Told to push ``joint`` toward its upper (``+1``) or lower (``−1``) end, they push
    as hard as they can: the torque on that joint rises to their maximum
    ``max_torque[joint, 0 if −1 else 1]`` (:data:`ISOMETRIC_MAX_TORQUE`) with a first-
    order rise of ``rise_s`` (0.3 s: the plateau within about a second, as isometric
    protocols ask — build up to the maximum, no jerk [E]) and holds it; told to rest
    (``0``), it decays the same way. Every other joint is relaxed; the tissues
    (:class:`TissueParams`) resist past the passive range. The arm's own weight stays
    the robot's to carry (the push is on top of it). :meth:`torque` is called once
    per plant step of ``dt`` [s] (the plant holds the patient's torque over its step).
    """

    def __init__(
        self,
        max_torque: Vec,
        tissue: TissueParams,
        rise_s: float = 0.3,
        dt: float = 1e-3,
    ) -> None:
        mx = np.asarray(max_torque, float)
        if mx.shape != (tissue.lower.size, 2) or not (np.isfinite(mx).all() and (mx >= 0).all()):
            raise InvalidParameter("max_torque must be (n, 2) finite values >= 0")
        _check("rise_s", rise_s, 1e-3, 5.0)
        _check("dt", dt, 1e-5, 0.1)
        self.max_torque, self.tissue = mx, tissue
        self.n = tissue.lower.size
        self._alpha = dt / (rise_s + dt)
        self._aim = np.zeros(self.n)  # [N·m] the effort asked for
        self._drive = np.zeros(self.n)  # [N·m] the effort produced (rising toward the aim)
        self.relaxed = True

    @classmethod
    def default(cls, n: int = 7) -> IsometricEffort:
        """:data:`ISOMETRIC_MAX_TORQUE` with :meth:`TissueParams.default`."""
        return cls(np.array(ISOMETRIC_MAX_TORQUE[:n], dtype=float), TissueParams.default(n))

    def instruct(self, q: Vec, joint: int | None, direction: int) -> None:
        """Push ``joint`` as hard as they can toward its upper (``+1``) or lower
        (``−1``) end, or rest (``0``, or ``joint`` ``None``)."""
        if direction not in (-1, 0, 1):
            raise InvalidParameter(f"direction must be -1, 0 or +1, not {direction!r}")
        if joint is not None and not 0 <= joint < self.n:
            raise InvalidParameter(f"joint must be 0..{self.n - 1}, not {joint!r}")
        self._aim[:] = 0.0
        if joint is not None and direction:
            self._aim[joint] = direction * self.max_torque[joint, 0 if direction < 0 else 1]
        self.relaxed = not self._aim.any()

    def relax(self) -> None:
        self.instruct(np.zeros(self.n), None, 0)

    def torque(self, q: Vec, qd: Vec, own_gravity: Vec) -> Vec:
        """The push plus the tissues (n,) [N·m] this step (``own_gravity`` unused)."""
        self._drive += self._alpha * (self._aim - self._drive)
        return self._drive + self.tissue.torque(q, qd)


THERAPIST_MAX_TORQUE = (30.0, 30.0, 15.0, 15.0, 5.0, 5.0, 5.0)
"""The most torque per joint a therapist's hands put on the arm while guiding it [N·m]
[E] (a firm guiding grip; under the device's 40/20/9 N·m)."""


class TherapistHand:
    """A simulated therapist guiding the arm along a demonstration path (teach and
    replay). Joint torques (n,) [N·m] on the arm::

        τ = G_p(q) + sat(kp (q_d(τ) − q) + kd (q̇_d(τ) − q̇), ±max_torque)

    ``G_p``: the gravity torque of the patient's own segments (the therapist holds the
    relaxed arm up, as they do); the path ``q_d`` is linear between its samples ``t``
    (m,) [s] and ``q`` (m, n) [rad], its velocity the slope between them; before the
    first sample it is the first one, after the last one the last one (the hand holds).
    The path's time ``τ`` runs from :meth:`begin` (plant time), stands still from
    :meth:`pause` to :meth:`resume`. Before :meth:`begin` the hand is off the arm (no
    torque). ``kp``, ``kd`` [E]: a firm grip (at 200 N·m/rad, 3° of lag take 10 N·m).
    """

    def __init__(
        self,
        t: Vec,
        q: Vec,
        kp: float = 200.0,
        kd: float = 10.0,
        max_torque: Vec | None = None,
    ) -> None:
        ts = np.asarray(t, float).reshape(-1)
        qs = np.asarray(q, float)
        if ts.size < 2 or qs.ndim != 2 or qs.shape[0] != ts.size:
            raise InvalidParameter("the path needs >= 2 samples: t (m,), q (m, n)")
        if not (np.isfinite(ts).all() and np.isfinite(qs).all() and (np.diff(ts) > 0).all()):
            raise InvalidParameter("the path's times must be finite and increase strictly")
        self.n = qs.shape[1]
        mx = np.asarray(THERAPIST_MAX_TORQUE[: self.n] if max_torque is None else max_torque)
        if mx.shape != (self.n,) or not (np.isfinite(mx).all() and (mx >= 0).all()):
            raise InvalidParameter(f"max_torque must be ({self.n},) finite values >= 0")
        _check("kp", kp, 0.0, 1e5)
        _check("kd", kd, 0.0, 1e4)
        self.t, self.q = ts - ts[0], qs
        self._v = np.vstack([np.diff(qs, axis=0) / np.diff(ts)[:, None], np.zeros(self.n)])
        self.kp, self.kd, self.max_torque = kp, kd, mx.astype(float)
        self.duration = float(self.t[-1])
        self._t0: float | None = None
        self._paused_at: float | None = None

    def begin(self, t: float) -> None:
        """Take the arm: the path starts now (plant time ``t`` [s])."""
        self._t0, self._paused_at = float(t), None

    def pause(self, t: float) -> None:
        if self._t0 is not None and self._paused_at is None:
            self._paused_at = float(t)

    def resume(self, t: float) -> None:
        if self._t0 is not None and self._paused_at is not None:
            self._t0 += float(t) - self._paused_at
            self._paused_at = None

    @property
    def begun(self) -> bool:
        return self._t0 is not None

    @property
    def paused(self) -> bool:
        return self._paused_at is not None

    def elapsed(self, t: float) -> float:
        """The path's own time at plant time ``t`` [s] (0 before :meth:`begin`)."""
        if self._t0 is None:
            return 0.0
        return (self._paused_at if self._paused_at is not None else float(t)) - self._t0

    def target(self, t: float) -> tuple[Vec, Vec]:
        """``(q_d, q̇_d)`` (n,) each at plant time ``t``; at rest while paused."""
        s = self.elapsed(t)
        i = int(np.clip(np.searchsorted(self.t, s, side="right") - 1, 0, self.t.size - 2))
        w = min(max((s - self.t[i]) / (self.t[i + 1] - self.t[i]), 0.0), 1.0)
        qd = self.q[i] + w * (self.q[i + 1] - self.q[i])
        moving = 0.0 <= s < self.duration and self._paused_at is None
        return qd, (self._v[i] if moving else np.zeros(self.n))

    def torque(self, t: float, q: Vec, qd: Vec, own_gravity: Vec) -> Vec:
        """The hand's torque (n,) [N·m] at plant time ``t`` [s], ``q`` [rad], ``qd``
        [rad/s]; ``own_gravity`` (n,) [N·m] is ``G_p(q)``."""
        if self._t0 is None:
            return np.zeros(self.n)
        q_d, v_d = self.target(t)
        push = np.clip(
            self.kp * (q_d - q) + self.kd * (v_d - qd), -self.max_torque, self.max_torque
        )
        out: Vec = own_gravity + push
        return out


class ExerciseFollowing:
    """The simulated patient doing the exercise they were shown, as well as they can.

        ``poses`` (m, n) [rad]: the poses of the plan in order (its start, then each
        repetition's turning points); ``bases`` (m, n) [rad]: for each, the start pose of
        its exercise; ``capability`` c ∈ [0, 1]: how much of each movement the patient can
        do (0: does not move at all, no force; 1: the whole movement). ``lower``/``upper``
        (n,) [rad]: the patient's true range (:class:`VoluntaryParams`); ``fk``: the handle
        position (3,) [m] of a pose (the plant's own kinematics).

        The patient's aim for pose k is ``a_k = clip(b_k + c (p_k − b_k), lower, upper)`` (a
        movement scaled about the exercise's start). They push the handle the way their
        joints would take it toward a point ``overshoot`` past the aim (a patient told "up …
        and down" pushes on through the turn rather than easing into it)::

            δ = clip(a_k + overshoot · u_k − q, ±step)
            F = max_force · min(1, ‖a_k + overshoot · u_k − q‖∞ / step) · unit(fk(q + δ) − x)

    (the norm on the joints the stroke moves; δ on every joint: the patient also keeps the
    exercise's posture on the others)
        (``u_k``: the stroke's direction, scaled to 1 on its largest joint; no overshoot at
        the last pose, where the force fades as the arm arrives). They turn to pose k + 1
        once the arm has *passed* the aim along the stroke, or is within ``reach`` of it and
        has (nearly) stopped (``|q̇| ≤ still`` on the stroke's joints: the robot or the
        path has turned), or is within ``reach / 6``. While :attr:`resting` they let go
        (F = 0). O(n) and one forward kinematics per step.
    """

    def __init__(
        self,
        poses: Vec,
        bases: Vec,
        capability: float,
        lower: Vec,
        upper: Vec,
        fk: Callable[[Vec], Vec],
        max_force: float = 20.0,  # [N] [E]
        step: float = math.radians(10.0),  # [rad] [E]
        reach: float = math.radians(3.0),  # [rad] [E]
        still: float = math.radians(3.0),  # [rad/s] [E]
        overshoot: float = math.radians(10.0),  # [rad] [E]
    ) -> None:
        p, b = np.asarray(poses, float), np.asarray(bases, float)
        if p.ndim != 2 or p.shape != b.shape or p.shape[0] < 1:
            raise InvalidParameter("poses and bases must be (m, n) arrays of the same shape")
        _check("capability", capability, 0.0, 1.0)
        self.capability = float(capability)
        self.fk, self.max_force, self.step = fk, max_force, step
        self.reach, self.still = reach, still
        self.aims = np.clip(b + self.capability * (p - b), lower, upper)
        prev = np.vstack([self.aims[:1], self.aims[:-1]])
        move = self.aims - prev
        self.moving = np.abs(move) > math.radians(0.5)
        used = self.moving.any(axis=0)
        self.moving[~self.moving.any(axis=1)] = used if used.any() else True
        size = np.max(np.abs(move), axis=1)
        self.unit = move / np.maximum(size, 1e-9)[:, None]  # (m, n), 0 where no stroke
        self.pushed = np.clip(self.aims + overshoot * self.unit, lower, upper)
        self.pushed[-1] = self.aims[-1]  # the end: arrive, do not push past
        self.k = 0  # the pose aimed at
        self.resting = False
        self._f = np.zeros(3)

    def _turn(self, q: Vec, qd: Vec) -> bool:
        k, mask = self.k, self.moving[self.k]
        off = q - self.aims[k]
        dist = float(np.max(np.abs(off[mask])))
        passed = bool(self.unit[k].any()) and float(off @ self.unit[k]) > 0.0
        slow = float(np.max(np.abs(qd[mask]))) <= self.still
        return passed or dist <= self.reach / 6 or (dist <= self.reach and slow)

    def force(self, q: Vec, qd: Vec, handle_pos: Vec) -> Vec:
        """The handle force (3,) [N] at ``q`` [rad], ``qd`` [rad/s], handle ``handle_pos``."""
        f = self._f
        if self.resting or self.capability == 0.0:
            f[:] = 0.0
            return f
        last = self.aims.shape[0] - 1
        if self.k < last and self._turn(q, qd):
            self.k += 1
        k = self.k
        delta = self.pushed[k] - q  # the others held at the exercise's posture
        far = float(np.max(np.abs(delta[self.moving[k]])))
        np.clip(delta, -self.step, self.step, out=delta)
        np.subtract(self.fk(q + delta), handle_pos, out=f)
        norm = float(np.linalg.norm(f))
        if norm < 1e-6:
            f[:] = 0.0
            return f
        f *= self.max_force * min(1.0, far / self.step) / norm
        return f
