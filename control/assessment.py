"""Assessment with the robot: the guided protocols and their modes.

An assessment is a session of a special mode: a reference generator
(:class:`~control.modes.ReferenceGenerator`) tracked by the same controller under the
same safety layer as any therapy session (:func:`assessment_mode` picks it by kind,
:data:`ASSESSMENT_KINDS`). Here:

- :func:`rom_protocol` — the guided protocol of an active range-of-motion assessment:
  per joint, "move as far as you can one way", then "the other way", then rest. Each
  :class:`Phase` is an instruction the therapist gives (the simulated patient follows
  the same list, ``plant.human.VoluntaryMotion``);
- :class:`TransparentMode` — the robot *transparent* on the instructed joint: its own
  dynamics (gravity, inertia, Coriolis, friction: the device model the controller
  knows) are compensated and the patient's torque, estimated from the actuators'
  torque, moves the reference (a joint-space admittance); every other joint holds
  still. The measured range per joint is the result (``"rom-active"``);
- :class:`PassiveRomMode` (``"rom-passive"``) — the robot moves the relaxed patient's
  joint at :data:`PASSIVE_SPEED` toward each end until their resistance exceeds
  :data:`PASSIVE_THRESHOLD`, or the wall, then brings it back;
- :class:`IsometricMode` (``"strength"``) — the robot holds each joint at mid-range
  while the patient pushes each way; the peak sustained torque per direction.

Both are guided modes (:class:`GuidedMode`): the robot moves, phases end on a condition
(met the patient, arrived) or their time, and ``τ̂p`` is taken with the patient's arm
in the model (their record's estimate) and against its value at rest just before.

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
from typing import Any

import numpy as np
import numpy.typing as npt

from plant import JointState, Robot

from .base import InvalidGain, RefSample
from .modes import ReferenceGenerator, _check, _narrowed
from .references import Limits

__all__ = [
    "ASSESSMENT_KINDS",
    "PASSIVE_SPEED",
    "PASSIVE_THRESHOLD",
    "STRENGTH_WINDOW_S",
    "GuidedMode",
    "IsometricMode",
    "PassiveRomMode",
    "Phase",
    "TransparentMode",
    "assessment_mode",
    "rom_protocol",
]

Vec = npt.NDArray[np.float64]

ASSESSMENT_KINDS = ("rom-active", "rom-passive", "strength")
"""The assessments this module runs: active ROM (:class:`TransparentMode`), passive
ROM (:class:`PassiveRomMode`), isometric strength (:class:`IsometricMode`)."""

ADMITTANCE_DAMPING = (20.0, 20.0, 10.0, 10.0, 2.5, 2.5, 2.5)
"""``B`` per joint [N·m·s/rad] [E]: a patient's full voluntary torque (``plant``'s
8/4/1.5 N·m) moves the joint at 0.4–0.5 rad/s (a 140° pronation range in ≈ 5 s)."""


@dataclass(frozen=True)
class Phase:
    """One instruction: ``joint`` (0-based) toward its upper end (``direction`` +1),
    its lower end (−1), or rest (0), for ``duration`` [s] (at most, in a
    :class:`GuidedMode`). ``action``: what happens — ``"move"`` (the patient moves,
    active ROM), ``"rest"``, ``"passive"`` (the robot moves the relaxed joint),
    ``"return"`` (the robot brings it back), ``"position"`` (the robot moves it to the
    test pose), ``"push"`` (the patient pushes, the robot holds)."""

    joint: int
    direction: int
    duration: float
    action: str = "move"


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
        out += [Phase(j, 0, rest_s, "rest"), Phase(j, 1, move_s), Phase(j, -1, move_s)]
    out.append(Phase(joints[-1], 0, rest_s, "rest"))
    return tuple(out)


class _Protocol(ReferenceGenerator):
    """What every assessment mode has: walls inside the ROM (``lower``, ``upper``
    [rad]) that a narrowed ROM narrows, and a protocol with the phase in force."""

    lower: Vec
    upper: Vec
    protocol: tuple[Phase, ...]
    phase_index: int

    def tighten(self, lower: Vec, upper: Vec) -> None:
        """A narrowed ROM while it runs: the walls narrow (never widen)."""
        lo, hi = _narrowed(self.n, lower, upper, self.lower, self.upper)
        self.lower[:] = lo
        self.upper[:] = hi

    @property
    def phase(self) -> Phase | None:
        """The instruction in force (``None`` before the start or once done)."""
        i = self.phase_index
        return self.protocol[i] if 0 <= i < len(self.protocol) else None


class TransparentMode(_Protocol):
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
        all_free: bool = False,  # teach and replay: every joint follows (_follow)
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
        # the same, as Python floats for _follow's scalar arithmetic (the walls are not:
        # a live edit narrows them, set_limits)
        self._mass, self._damping = self.mass.tolist(), self.damping.tolist()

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

    @property
    def done(self) -> bool:
        return self._elapsed >= self.duration

    @property
    def progress(self) -> float:
        """Share of the protocol played, in [0, 1]."""
        return min(1.0, self._elapsed / self.duration) if self.duration > 0 else 1.0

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
        w = self.qd.copy()  # the new reference velocity
        dv_max = self.a_max * dt
        w -= np.clip(w, -dv_max, dv_max)  # a held joint brakes to rest
        joints = range(self.n) if self.all_free else (j,) if j >= 0 else ()
        if joints:  # Python floats: numpy's per-element indexing costs more than the arithmetic
            now = (self.tau_patient.tolist(), self.qd.tolist(), self.q.tolist())
            walls = (self.lower.tolist(), self.upper.tolist())
            qm = q_meas.tolist() if finite else None
            for k in joints:
                w[k] = self._follow(k, dt, *now, walls, qm)
        q_new = np.clip(self.q + dt * w, self.lower, self.upper)
        w = (q_new - self.q) / dt
        self.qdd[:] = (w - self.qd) / dt
        self.qd[:] = w
        self.q[:] = q_new
        return RefSample(self.q.copy(), self.qd.copy(), self.qdd.copy())

    def _follow(
        self,
        j: int,
        dt: float,
        tau_p: list[float],
        qd: list[float],
        q: list[float],
        walls: tuple[list[float], list[float]],
        q_meas: list[float] | None,
    ) -> float:
        """The new reference velocity [rad/s] of joint ``j`` following the patient: an
        admittance m·v̇ = f − b·v (implicit Euler) of the filtered τ̂p past the dead
        band, the speed capped, braking so as to stop at the walls and (``q_meas``: the
        measured arm, ``None`` when not finite) within ``max_lead`` of the arm, the
        change of speed bounded by ``acceleration``. ``tau_p``, ``qd``, ``q``: this
        tick's τ̂p [N·m], reference velocity and position, (n,) lists; ``walls``: the
        lower and upper walls [rad]. Active ROM frees
        the protocol's current joint; teach and replay (``all_free``) every joint."""
        f = tau_p[j]
        f = math.copysign(max(abs(f) - self.deadband, 0.0), f)
        m, b = self._mass[j], self._damping[j]
        v = (qd[j] + dt * f / m) / (1.0 + dt * b / m)
        v = min(max(v, -self.max_speed), self.max_speed)
        lo, hi = walls[0][j], walls[1][j]
        if q_meas is not None:
            hi = min(hi, q_meas[j] + self.max_lead)
            lo = max(lo, q_meas[j] - self.max_lead)
        ab = 0.5 * self.a_max
        v = min(v, math.sqrt(2.0 * ab * max(hi - q[j], 0.0)))
        v = max(v, -math.sqrt(2.0 * ab * max(q[j] - lo, 0.0)))
        dv_max = self.a_max * dt
        return min(max(v, qd[j] - dv_max), qd[j] + dv_max)


PASSIVE_SPEED = math.radians(10.0)
"""[rad/s] the passive assessment's sweep speed, 10°/s [E]: slow enough that a relaxed
patient's spasticity (catch velocity 0.3 rad/s, ``plant``) is not provoked and the stop
at the first resistance comes within a fraction of a degree."""
PASSIVE_THRESHOLD = (3.0, 3.0, 2.0, 2.0, 1.0, 1.0, 1.0)
"""[N·m] per joint [E]: the resistance (the patient's estimated torque against the
sweep, beyond what it was at rest before the sweep) at which a passive sweep ends: a
firm end feel, far above the estimate's noise (≈ 0.1 N·m filtered) and the drift of
the arm's weight estimate over a sweep."""
STRENGTH_WINDOW_S = 0.5
"""[s] the isometric result is the peak of the torque averaged over this window (the
"peak sustained" torque: a single-sample peak would count the noise) [E]."""


def _joints(joints: Sequence[int], n: int) -> list[int]:
    js = [int(j) for j in joints]
    if not js or len(set(js)) != len(js):
        raise InvalidGain("joints must name each assessed joint once (at least one)")
    for j in js:
        if not 0 <= j < n:
            raise InvalidGain(f"joint {j} is not one of the robot's 0..{n - 1}")
    return js


class GuidedMode(_Protocol):
    """A guided protocol where the robot moves (passive ROM, isometric strength).

    The protocol is a list of :class:`Phase` with an ``action``; a phase ends when its
    condition is met (the sweep met the patient, the arm arrived) or its time is up.
    :attr:`protocol` holds the planned durations (known once :meth:`reset` saw the
    pose): :attr:`duration` is the time spent so far plus the plan of what is left, so
    it shrinks as phases end early; :attr:`progress` is the share done.

    The patient's torque ``τ̂p`` is estimated as in :class:`TransparentMode` but with
    ``model`` — the device *with the patient's arm as their record estimates it*
    (Winter's table from height and mass) — so that a relaxed arm's weight is not
    taken for resistance: ``τ̂p = model.ID(q, q̇, q̈d) − τ_measured``, low-passed at
    ``filter_hz``; each result is measured against ``τ̂p`` at rest just before (what
    the estimate of the arm's weight misses at that pose). The reference of the joint
    that moves is a rate-limited approach (``speed``, ``acceleration``); every other
    joint holds.
    """

    def __init__(
        self,
        robot: Robot,
        limits: Limits,
        joints: Sequence[int],
        model: Robot | None = None,
        speed: float = PASSIVE_SPEED,
        acceleration: float = math.radians(90.0),  # [rad/s²]
        rest_s: float = 1.0,
        filter_hz: float = 10.0,
        wall_margin: float = math.radians(2.0),
    ) -> None:
        n = robot.n
        if limits.n != n:
            raise InvalidGain(f"limits have {limits.n} joints, robot {n}")
        self.robot, self.limits, self.n = robot, limits, n
        self.model = model if model is not None else robot
        if self.model.n != n:
            raise InvalidGain(f"the model has {self.model.n} joints, robot {n}")
        self.joints = _joints(joints, n)
        self.assessed = sorted(self.joints)
        self.speed = _check("speed", speed, math.radians(1.0), math.radians(45.0))
        self.a_max = _check("acceleration", acceleration, 1e-3)
        self.rest_s = _check("rest_s", rest_s, 0.2, 10.0)
        fc = _check("filter_hz", filter_hz, 0.1, 500.0)
        self._rc = 1.0 / (2.0 * math.pi * fc)
        margin = _check("wall_margin", wall_margin, 0.0)
        self.lower: Vec = limits.lower + margin  # walls [rad]
        self.upper: Vec = limits.upper - margin
        self.q: Vec = np.zeros(n)  # reference [rad]
        self.qd: Vec = np.zeros(n)
        self.qdd: Vec = np.zeros(n)
        self.tau_patient: Vec = np.zeros(n)  # filtered τ̂p [N·m]
        self.baseline: Vec = np.zeros(n)  # τ̂p at rest before the phase in force [N·m]
        self._base_sum = 0.0
        self._base_count = 0
        self.protocol: tuple[Phase, ...] = ()
        self.phase_index = -1
        self._t0 = 0.0
        self._elapsed = 0.0
        self._phase_t0 = 0.0  # [s] when the phase in force began (protocol time)
        self._spent = 0.0  # [s] the phases already ended took this long

    # ------------------------------------------------------------- subclasses
    def _plan(self, q: Vec) -> list[Phase]:
        """The protocol from the start pose ``q`` (n,) [rad]."""
        raise NotImplementedError

    def _phase_update(self, ph: Phase, q_meas: float, finite: bool, dt: float) -> bool:
        """Set :attr:`qd` for ``ph`` (one period, :meth:`_approach`); ``True`` ends the
        phase now. ``q_meas`` [rad]: the measured angle of ``ph.joint``."""
        raise NotImplementedError

    def _phase_start(self, ph: Phase) -> None:
        """Called when ``ph`` comes into force (results bookkeeping)."""

    # ---------------------------------------------------------------- contract
    def reset(self, state: JointState) -> None:
        q = np.where(np.isfinite(state.q), state.q, 0.5 * (self.limits.lower + self.limits.upper))
        np.clip(q, self.lower, self.upper, out=self.q)
        self.qd[:] = 0.0
        self.qdd[:] = 0.0
        self.tau_patient[:] = 0.0
        self.baseline[:] = 0.0
        self.protocol = tuple(self._plan(self.q.copy()))
        self._t0 = float(state.t)
        self._elapsed = self._phase_t0 = self._spent = 0.0
        self.phase_index = 0
        self._phase_start(self.protocol[0])

    @property
    def done(self) -> bool:
        return self.phase_index >= len(self.protocol) > 0

    @property
    def duration(self) -> float:
        """[s] spent so far plus the plan of what is left (0 before :meth:`reset`)."""
        i = self.phase_index
        if i < 0:
            return 0.0
        if i >= len(self.protocol):
            return self._spent
        ph = self.protocol[i]
        left = max(ph.duration - (self._elapsed - self._phase_t0), 0.0)
        return self._elapsed + left + sum(p.duration for p in self.protocol[i + 1 :])

    @property
    def progress(self) -> float:
        if self.done:
            return 1.0
        d = self.duration
        return min(1.0, self._elapsed / d) if d > 0 else 0.0

    def update(self, t: float, dt: float, state: JointState) -> RefSample:
        if not dt > 0.0 or self.phase is None:
            self.qd[:] = 0.0
            self.qdd[:] = 0.0
            return RefSample(self.q.copy(), self.qd.copy(), self.qdd.copy())
        self._elapsed = float(t) - self._t0
        q_meas, qd_meas = state.q, state.qd
        finite = bool(
            np.isfinite(q_meas).all()
            and np.isfinite(qd_meas).all()
            and np.isfinite(state.tau_measured).all()
        )
        if finite:
            tau_p = self.model.inverse_dynamics(q_meas, qd_meas, self.qdd) - state.tau_measured
            self.tau_patient += (dt / (self._rc + dt)) * (tau_p - self.tau_patient)
        ph = self.phase
        assert ph is not None
        j = ph.joint
        if ph.action == "rest" and finite and self._elapsed - self._phase_t0 >= 0.5 * ph.duration:
            # the second half of a rest: the baseline the next phase is measured from
            self._base_sum += float(self.tau_patient[j])
            self._base_count += 1
        w_old = self.qd.copy()
        end = self._phase_update(ph, float(q_meas[j]), finite, dt)
        q_new = np.clip(self.q + dt * self.qd, self.lower, self.upper)
        self.qd[:] = (q_new - self.q) / dt
        self.qdd[:] = (self.qd - w_old) / dt
        self.q[:] = q_new
        if end or self._elapsed - self._phase_t0 >= ph.duration:
            self._next()
        return RefSample(self.q.copy(), self.qd.copy(), self.qdd.copy())

    # ---------------------------------------------------------------- helpers
    def _next(self) -> None:
        ph = self.protocol[self.phase_index]
        if ph.action == "rest" and self._base_count:
            self.baseline[ph.joint] = self._base_sum / self._base_count
        self._base_sum, self._base_count = 0.0, 0
        self._spent = self._elapsed
        self._phase_t0 = self._elapsed
        self.phase_index += 1
        if self.phase is not None:
            self._phase_start(self.phase)
        else:
            self.qd[:] = 0.0

    def _approach(self, j: int, target: float, dt: float) -> bool:
        """Set :attr:`qd` for one period: joint ``j`` toward ``target`` [rad] at up to
        :attr:`speed` (braking to arrive at rest), every other joint braking to rest;
        ``True`` once ``j`` is there at rest."""
        dv = self.a_max * dt
        w = self.qd
        vj = float(w[j])
        w -= np.clip(w, -dv, dv)  # all brake
        d = target - float(self.q[j])
        v = math.copysign(min(self.speed, math.sqrt(2.0 * self.a_max * abs(d))), d)
        v = min(max(v, vj - dv), vj + dv)
        if abs(d) <= abs(v) * dt:
            v = d / dt  # the last step lands on the target
        w[j] = v
        return abs(d) < 1e-9 and abs(float(self.qd[j])) < 1e-9

    def _plan_move(self, distance: float) -> float:
        """[s] a move of ``distance`` [rad] at :attr:`speed`, with a margin."""
        return float(abs(distance) / self.speed + 2.0 * self.speed / self.a_max + 1.0)


class PassiveRomMode(GuidedMode):
    """Passive range of motion: per assessed joint, the robot moves the relaxed
    patient's joint at :data:`PASSIVE_SPEED` toward its upper end, then (after coming
    back) toward its lower end, until the patient's resistance — ``−direction ·
    (τ̂p − baseline)`` above ``threshold[j]`` [N·m] — or the wall (the patient's or
    device's limit, ``wall_margin`` inside) or the therapist's stop; then it returns to
    where the joint started. The measured extreme of the joint during each sweep is
    that end of the passive range; :meth:`results` says which of resistance or limit
    ended it.

    Phases: ``rest`` (baseline), ``passive`` (the sweep, ``direction`` ±1), ``return``;
    per joint ``rest, passive +1, return, rest, passive −1, return``; a last ``rest``.
    """

    def __init__(
        self,
        robot: Robot,
        limits: Limits,
        joints: Sequence[int],
        model: Robot | None = None,
        threshold: Sequence[float] = PASSIVE_THRESHOLD,
        **kw: float,
    ) -> None:
        super().__init__(robot, limits, joints, model, **kw)
        th = np.asarray(threshold, float)
        if th.shape != (self.n,) or not (np.isfinite(th).all() and (th > 0).all()):
            raise InvalidGain(f"threshold must be ({self.n},) positive values [N·m]")
        self.threshold = th
        self.start: Vec = np.zeros(self.n)  # where each joint's test began [rad]
        self.reached: Vec = np.full((2, self.n), np.nan)  # [lower, upper] [rad]
        self.reason: list[list[str | None]] = [[None] * self.n, [None] * self.n]
        self.resistance = 0.0  # [N·m] against the sweep in force, now

    def _plan(self, q: Vec) -> list[Phase]:
        self.start[:] = q
        self.reached[:] = np.nan
        self.reason = [[None] * self.n, [None] * self.n]
        out: list[Phase] = []
        for j in self.joints:
            up, down = self.upper[j] - q[j], q[j] - self.lower[j]
            out += [
                Phase(j, 0, self.rest_s, "rest"),
                Phase(j, 1, self._plan_move(up), "passive"),
                Phase(j, 1, self._plan_move(up), "return"),
                Phase(j, 0, self.rest_s, "rest"),
                Phase(j, -1, self._plan_move(down), "passive"),
                Phase(j, -1, self._plan_move(down), "return"),
            ]
        out.append(Phase(self.joints[-1], 0, self.rest_s, "rest"))
        return out

    def _phase_start(self, ph: Phase) -> None:
        self.resistance = 0.0
        if ph.action == "passive":
            side = 1 if ph.direction > 0 else 0
            self.reached[side, ph.joint] = self.q[ph.joint]

    def _phase_update(self, ph: Phase, q_meas: float, finite: bool, dt: float) -> bool:
        j = ph.joint
        if ph.action == "passive":
            side = 1 if ph.direction > 0 else 0
            if finite:
                r = self.reached[side, j]
                self.reached[side, j] = max(r, q_meas) if side else min(r, q_meas)
                self.resistance = -ph.direction * float(self.tau_patient[j] - self.baseline[j])
            if self.resistance >= self.threshold[j]:
                self.reason[side][j] = "resistance"
                self._approach(j, float(self.q[j]), dt)  # brake; the return turns back
                return True
            wall = float(self.upper[j] if side else self.lower[j])
            if self._approach(j, wall, dt):
                self.reason[side][j] = "limit"
                return True
            return False
        if ph.action == "return":
            return self._approach(j, float(self.start[j]), dt)
        self._approach(j, float(self.q[j]), dt)  # rest: hold
        return False

    def results(self) -> dict[str, list[Any]]:
        """Per joint (``None`` where not assessed or not yet reached): ``lower_deg``,
        ``upper_deg`` — the passive range measured [deg]; ``lower_end``,
        ``upper_end`` — what ended each sweep, ``"resistance"`` (the patient's) or
        ``"limit"`` (the wall: the patient's or device's limit came first)."""
        out: dict[str, list[Any]] = {}
        for side, name in ((0, "lower"), (1, "upper")):
            deg: list[Any] = [None] * self.n
            end: list[Any] = [None] * self.n
            for j in self.assessed:
                if self.reason[side][j] is not None:
                    deg[j] = round(math.degrees(float(self.reached[side, j])), 2)
                    end[j] = self.reason[side][j]
            out[f"{name}_deg"], out[f"{name}_end"] = deg, end
        return out


class IsometricMode(GuidedMode):
    """Isometric strength: per assessed joint, the robot moves the joint (the patient
    relaxed) to its test pose — the middle of its range, the walls' midpoint — and
    holds it still while the patient pushes as hard as they can toward the upper end
    (``push_s``), rests, then toward the lower end. Every other joint holds where it
    is (a joint tested earlier stays at its test pose).

    The result per joint and direction is the *peak sustained* torque [N·m]: the
    largest mean over :data:`STRENGTH_WINDOW_S` of ``±(τ̂p − baseline)`` during that
    push (the baseline: ``τ̂p`` in the rest just before, the arm relaxed at the same
    pose, which takes out its weight and the model's error there). The joint's
    largest movement from the pose during the pushes is reported too (an isometric
    test holds it within a fraction of a degree). The rests (``rest_s``, 3 s) let a
    push die away before the next baseline is taken (their second half).

    Phases per joint: ``position``, ``rest``, ``push +1``, ``rest``, ``push −1``; a
    last ``rest``. ``dt`` [s] is the control period the window is counted in.
    """

    def __init__(
        self,
        robot: Robot,
        limits: Limits,
        joints: Sequence[int],
        model: Robot | None = None,
        push_s: float = 4.0,
        window_s: float = STRENGTH_WINDOW_S,
        dt: float = 1e-3,
        speed: float = math.radians(20.0),
        rest_s: float = 3.0,
        **kw: float,
    ) -> None:
        super().__init__(robot, limits, joints, model, speed=speed, rest_s=rest_s, **kw)
        self.push_s = _check("push_s", push_s, 1.0, 30.0)
        win = _check("window_s", window_s, 0.01, 0.5 * self.push_s)
        self._win = np.zeros(max(1, round(win / _check("dt", dt, 1e-5, 0.1))))
        self._k = 0
        self.pose: Vec = np.zeros(self.n)  # the test pose per joint [rad]
        self.peak: Vec = np.full((2, self.n), np.nan)  # [toward lower, upper] [N·m]
        self.moved: Vec = np.full(self.n, np.nan)  # the largest |q − pose| [rad]

    def _plan(self, q: Vec) -> list[Phase]:
        self.pose[:] = 0.5 * (self.lower + self.upper)
        self.peak[:] = np.nan
        self.moved[:] = np.nan
        out: list[Phase] = []
        for j in self.joints:
            out += [
                Phase(j, 0, self._plan_move(self.pose[j] - q[j]), "position"),
                Phase(j, 0, self.rest_s, "rest"),
                Phase(j, 1, self.push_s, "push"),
                Phase(j, 0, self.rest_s, "rest"),
                Phase(j, -1, self.push_s, "push"),
            ]
        out.append(Phase(self.joints[-1], 0, 0.5 * self.rest_s, "rest"))
        return out

    def _phase_start(self, ph: Phase) -> None:
        if ph.action == "push":
            self._win[:] = 0.0
            self._k = 0
            self.peak[1 if ph.direction > 0 else 0, ph.joint] = 0.0
            if not math.isfinite(self.moved[ph.joint]):
                self.moved[ph.joint] = 0.0

    def _phase_update(self, ph: Phase, q_meas: float, finite: bool, dt: float) -> bool:
        j = ph.joint
        if ph.action == "position":
            return self._approach(j, float(self.pose[j]), dt)
        self._approach(j, float(self.q[j]), dt)  # hold
        if ph.action == "push" and finite:
            side = 1 if ph.direction > 0 else 0
            m = self._win.size
            self._win[self._k % m] = ph.direction * (self.tau_patient[j] - self.baseline[j])
            self._k += 1
            if self._k >= m:
                self.peak[side, j] = max(self.peak[side, j], float(self._win.mean()))
            self.moved[j] = max(self.moved[j], abs(q_meas - float(self.pose[j])))
        return False

    def results(self) -> dict[str, list[float | None]]:
        """Per joint (``None`` where not assessed or not yet pushed): ``up_nm``,
        ``down_nm`` — the peak sustained torque toward the upper and the lower end
        [N·m]; ``pose_deg`` — the test pose; ``moved_deg`` — the largest movement
        from it during the pushes."""

        def col(v: Vec, scale: float = 1.0, digits: int = 2) -> list[float | None]:
            out: list[float | None] = [None] * self.n
            for j in self.assessed:
                if math.isfinite(v[j]):
                    out[j] = round(float(v[j]) * scale, digits)
            return out

        deg = math.degrees(1.0)
        pose = np.where(np.isfinite(self.moved), self.pose, np.nan)
        return {
            "up_nm": col(self.peak[1]),
            "down_nm": col(self.peak[0]),
            "pose_deg": col(pose, deg, 1),
            "moved_deg": col(self.moved, deg, 2),
        }


def assessment_mode(
    kind: str,
    robot: Robot,
    limits: Limits,
    joints: Sequence[int],
    model: Robot | None = None,
) -> TransparentMode | GuidedMode:
    """The mode that runs an assessment of ``kind`` (:data:`ASSESSMENT_KINDS`) on
    ``joints`` (0-based); ``model``: the device with the patient's arm estimate (the
    guided kinds; the device alone if ``None``). Refuses an unknown kind or bad joints
    (:class:`InvalidGain`)."""
    if kind == "rom-active":
        return TransparentMode(robot, limits, rom_protocol([int(j) for j in joints]))
    if kind == "rom-passive":
        return PassiveRomMode(robot, limits, joints, model)
    if kind == "strength":
        return IsometricMode(robot, limits, joints, model)
    raise InvalidGain(f"unknown assessment {kind!r}; known: {', '.join(ASSESSMENT_KINDS)}")
