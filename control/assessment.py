"""Assessment with the robot: the guided protocol and the transparent mode.

An assessment is a session of a special mode: a reference generator
(:class:`~control.modes.ReferenceGenerator`) tracked by the same controller under the
same safety layer as any therapy session. Here:

- :func:`rom_protocol` — the guided protocol of an active range-of-motion assessment:
  per joint, "move as far as you can one way", then "the other way", then rest. Each
  :class:`Phase` is an instruction the therapist gives (the simulated patient follows
  the same list, ``plant.human.VoluntaryMotion``);
- :class:`TransparentMode` — the robot *transparent* on the instructed joint: its own
  dynamics (gravity, inertia, Coriolis, friction: the device model the controller
  knows) are compensated and the patient's torque, estimated from the actuators'
  torque, moves the reference (a joint-space admittance); every other joint holds
  still. The measured range per joint is the result.

The patient's torque on the arm, from eq 1 with ``τp`` the patient::

    τ̂p = D(q) q̈d + C(q, q̇) q̇ + G(q) + F(q̇) − τ_measured        (n,) [N·m]

(the device model only: the patient's own arm weight is part of ``τ̂p`` — a patient
holds it, or it sinks), low-passed at ``filter_hz``. On the free joint ``j``::

    M_j q̈d + B_j q̇d = db(τ̂p_j)        (db: dead band ``deadband``)

integrated semi-implicitly, then the speed cap, braking toward the walls (the ROM
given, ``wall_margin`` inside), the leash to the measured arm (``max_lead``) and the
acceleration bound, as in :class:`~control.modes.ActiveMode`. Per update: one
inverse dynamics (RNEA) and O(n) numpy work; state in arrays allocated once.

May import: ``numpy``, ``plant``'s public API, and ``control``'s own modules.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from plant import JointState, Robot

from .base import InvalidGain, RefSample
from .modes import ReferenceGenerator, _check, _narrowed
from .references import Limits

__all__ = ["ASSESSMENT_KINDS", "Phase", "TransparentMode", "rom_protocol"]

Vec = npt.NDArray[np.float64]

ASSESSMENT_KINDS = ("rom-active",)
"""The assessments this module runs (passive ROM and isometric strength: not yet)."""

ADMITTANCE_DAMPING = (20.0, 20.0, 10.0, 10.0, 2.5, 2.5, 2.5)
"""``B`` per joint [N·m·s/rad] [E]: a patient's full voluntary torque (``plant``'s
8/4/1.5 N·m) moves the joint at 0.4–0.5 rad/s (a 140° pronation range in ≈ 5 s)."""


@dataclass(frozen=True)
class Phase:
    """One instruction: ``joint`` (0-based) toward its upper end (``direction`` +1),
    its lower end (−1), or rest (0), for ``duration`` [s]."""

    joint: int
    direction: int
    duration: float


def rom_protocol(
    joints: Sequence[int], move_s: float = 8.0, rest_s: float = 1.0
) -> tuple[Phase, ...]:
    """Active ROM, joint by joint: rest, up (``move_s``), down (``move_s``), rest.

    ``joints`` 0-based, each once, in the order given."""
    if not joints or len(set(joints)) != len(joints):
        raise InvalidGain("joints must name each assessed joint once (at least one)")
    _check("move_s", move_s, 1.0, 60.0)
    _check("rest_s", rest_s, 0.0, 10.0)
    out: list[Phase] = []
    for j in joints:
        out += [Phase(j, 0, rest_s), Phase(j, 1, move_s), Phase(j, -1, move_s)]
    out.append(Phase(joints[-1], 0, rest_s))
    return tuple(out)


class TransparentMode(ReferenceGenerator):
    """Active ROM: the instructed joint follows the patient; the others hold.

    ``protocol`` (from :func:`rom_protocol`) is played on the session clock from
    :meth:`reset`; :attr:`phase_index` says which instruction is in force (``-1``
    before the start, ``len(protocol)`` when done). :meth:`results` gives the
    measured range per assessed joint: the extremes of the *measured* position while
    that joint was the instructed one.
    """

    def __init__(
        self,
        robot: Robot,
        limits: Limits,
        protocol: Sequence[Phase],
        damping: Sequence[float] = ADMITTANCE_DAMPING,
        time_constant: float = 0.1,  # [s] M_j / B_j
        deadband: float = 0.3,  # [N·m] [E]
        filter_hz: float = 10.0,  # [Hz] low-pass on τ̂p [E]
        max_speed: float = math.radians(35.0),  # [rad/s] well under the plan limit
        acceleration: float = math.radians(180.0),  # [rad/s²]
        max_lead: float = 0.1,  # [rad] leash to the measured arm
        wall_margin: float = math.radians(2.0),  # [rad] walls inside ``limits``
        all_free: bool = False,  # teach and replay: every joint follows (_follow_all)
    ) -> None:
        n = robot.n
        if limits.n != n:
            raise InvalidGain(f"limits have {limits.n} joints, robot {n}")
        if not protocol:
            raise InvalidGain("the protocol is empty")
        for ph in protocol:
            if not 0 <= ph.joint < n or ph.direction not in (-1, 0, 1) or ph.duration < 0:
                raise InvalidGain(f"invalid phase {ph!r}")
        self.robot, self.limits, self.n = robot, limits, n
        self.protocol = tuple(protocol)
        self._ends = np.cumsum([ph.duration for ph in self.protocol])
        self.duration = float(self._ends[-1])  # [s]
        b = np.asarray(damping, float)
        if b.shape != (n,) or not (np.isfinite(b).all() and (b > 0).all()):
            raise InvalidGain(f"damping must be ({n},) positive values")
        self.damping = b
        self.mass = b * _check("time_constant", time_constant, 1e-3, 10.0)
        self.deadband = _check("deadband", deadband, 0.0)
        fc = _check("filter_hz", filter_hz, 0.1, 500.0)
        self._rc = 1.0 / (2.0 * math.pi * fc)
        self.max_speed = _check("max_speed", max_speed, 0.0)
        self.a_max = _check("acceleration", acceleration, 1e-3)
        self.max_lead = _check("max_lead", max_lead, 0.0)
        margin = _check("wall_margin", wall_margin, 0.0)
        self.lower: Vec = limits.lower + margin  # walls [rad]
        self.upper: Vec = limits.upper - margin
        self.q: Vec = np.zeros(n)  # reference [rad]
        self.qd: Vec = np.zeros(n)  # [rad/s]
        self.qdd: Vec = np.zeros(n)  # [rad/s²]
        self.tau_patient: Vec = np.zeros(n)  # filtered τ̂p [N·m]
        self.seen_min: Vec = np.full(n, np.inf)  # measured extremes per joint [rad]
        self.seen_max: Vec = np.full(n, -np.inf)
        self.assessed = sorted({ph.joint for ph in self.protocol})
        self.phase_index = -1
        self._t0 = 0.0
        self._elapsed = 0.0
        self.all_free = bool(all_free)

    # ---------------------------------------------------------------- contract
    def reset(self, state: JointState) -> None:
        """Start the protocol at the measured pose, at rest."""
        q = np.where(np.isfinite(state.q), state.q, 0.5 * (self.limits.lower + self.limits.upper))
        np.clip(q, self.lower, self.upper, out=self.q)
        self.qd[:] = 0.0
        self.qdd[:] = 0.0
        self.tau_patient[:] = 0.0
        self.seen_min[:] = np.inf
        self.seen_max[:] = -np.inf
        self._t0 = float(state.t)
        self._elapsed = 0.0
        self.phase_index = 0

    def tighten(self, lower: Vec, upper: Vec) -> None:
        """A narrowed ROM while it runs: the walls narrow (never widen)."""
        lo, hi = _narrowed(self.n, lower, upper, self.lower, self.upper)
        self.lower[:] = lo
        self.upper[:] = hi

    @property
    def done(self) -> bool:
        return self._elapsed >= self.duration

    @property
    def progress(self) -> float:
        """Share of the protocol played, in [0, 1]."""
        return min(1.0, self._elapsed / self.duration) if self.duration > 0 else 1.0

    @property
    def phase(self) -> Phase | None:
        """The instruction in force (``None`` before the start or once done)."""
        i = self.phase_index
        return self.protocol[i] if 0 <= i < len(self.protocol) else None

    def results(self) -> dict[str, list[float | None]]:
        """Measured range per joint [deg] (``None`` for joints not assessed)."""
        lo: list[float | None] = [None] * self.n
        hi: list[float | None] = [None] * self.n
        for j in self.assessed:
            if math.isfinite(self.seen_min[j]):
                lo[j] = round(math.degrees(self.seen_min[j]), 2)
                hi[j] = round(math.degrees(self.seen_max[j]), 2)
        return {"lower_deg": lo, "upper_deg": hi}

    def update(self, t: float, dt: float, state: JointState) -> RefSample:
        if not dt > 0.0:
            return RefSample(self.q.copy(), self.qd.copy(), self.qdd.copy())
        self._elapsed = float(t) - self._t0
        i = int(np.searchsorted(self._ends, self._elapsed, side="right"))
        self.phase_index = i
        q_meas, qd_meas = state.q, state.qd
        finite = bool(np.isfinite(q_meas).all() and np.isfinite(qd_meas).all())
        # τ̂p: what the patient adds to the device's own dynamics, low-passed
        if finite and np.isfinite(state.tau_measured).all():
            tau_p = self.robot.inverse_dynamics(q_meas, qd_meas, self.qdd) - state.tau_measured
            self.tau_patient += (dt / (self._rc + dt)) * (tau_p - self.tau_patient)
        ph = self.phase
        j = ph.joint if ph is not None else -1
        if finite and j >= 0:
            self.seen_min[j] = min(self.seen_min[j], float(q_meas[j]))
            self.seen_max[j] = max(self.seen_max[j], float(q_meas[j]))
        if self.all_free:
            return self._follow_all(dt, q_meas, finite)
        w = self.qd.copy()  # the new reference velocity
        dv_max = self.a_max * dt
        # every joint but the free one brakes to rest
        w -= np.clip(w, -dv_max, dv_max)
        if j >= 0:
            f = self.tau_patient[j]
            f = math.copysign(max(abs(f) - self.deadband, 0.0), f)
            m, b = self.mass[j], self.damping[j]
            v = (self.qd[j] + dt * f / m) / (1.0 + dt * b / m)
            v = min(max(v, -self.max_speed), self.max_speed)
            hi, lo = self.upper[j], self.lower[j]
            if finite:
                hi = min(hi, float(q_meas[j]) + self.max_lead)
                lo = max(lo, float(q_meas[j]) - self.max_lead)
            ab = 0.5 * self.a_max
            v = min(v, math.sqrt(2.0 * ab * max(hi - self.q[j], 0.0)))
            v = max(v, -math.sqrt(2.0 * ab * max(self.q[j] - lo, 0.0)))
            v = min(max(v, self.qd[j] - dv_max), self.qd[j] + dv_max)
            w[j] = v
        q_new = np.clip(self.q + dt * w, self.lower, self.upper)
        w = (q_new - self.q) / dt
        self.qdd[:] = (w - self.qd) / dt
        self.qd[:] = w
        self.q[:] = q_new
        return RefSample(self.q.copy(), self.qd.copy(), self.qdd.copy())

    def _follow_all(self, dt: float, q_meas: Vec, finite: bool) -> RefSample:
        """Teach and replay (``all_free``): the admittance of :meth:`update` on every
        joint at once, the protocol's phases only timing the run. The same dead band,
        speed cap, braking toward the walls, leash and acceleration bound, per joint."""
        f = self.tau_patient
        f = np.sign(f) * np.maximum(np.abs(f) - self.deadband, 0.0)
        m, b = self.mass, self.damping
        v = (self.qd + dt * f / m) / (1.0 + dt * b / m)
        np.clip(v, -self.max_speed, self.max_speed, out=v)
        hi, lo = self.upper, self.lower
        if finite:
            hi = np.minimum(hi, q_meas + self.max_lead)
            lo = np.maximum(lo, q_meas - self.max_lead)
        ab = 0.5 * self.a_max
        v = np.minimum(v, np.sqrt(2.0 * ab * np.maximum(hi - self.q, 0.0)))
        v = np.maximum(v, -np.sqrt(2.0 * ab * np.maximum(self.q - lo, 0.0)))
        dv_max = self.a_max * dt
        v = np.clip(v, self.qd - dv_max, self.qd + dv_max)
        q_new = np.clip(self.q + dt * v, self.lower, self.upper)
        w = (q_new - self.q) / dt
        self.qdd[:] = (w - self.qd) / dt
        self.qd[:] = w
        self.q[:] = q_new
        return RefSample(self.q.copy(), self.qd.copy(), self.qdd.copy())
