"""Reference safety checks, and the approach segment that starts every session.

Every exercise is checked before it runs (``plant.md``, "Patient safety limits"):

- position against the per-joint ``[lower, upper]`` range of motion;
- velocity and acceleration against per-joint limits;
- predicted torque — inverse dynamics of the robot *plus the patient's arm* along
  the reference, ``τ = D q̈d + C q̇d + G + F`` — against the torque limits.

:func:`validate_reference` returns a :class:`ValidationReport` listing, per joint and
limit, the *first* time the reference breaks it (e.g. "J4 velocity 1.83 rad/s
exceeds 1.57 rad/s at t = 3.21 s"); :func:`check_reference` raises
:class:`ReferenceRejected` with the same messages.

The approach segment (``control.md`` §1): a session starts wherever the arm is, so
:func:`approach` prepends a minimum-jerk move from the measured pose to the
exercise's start state ``(q, q̇, q̈)(0)`` — a quintic, so position, velocity and
acceleration are continuous at the junction and the prescribed-performance band's
assumption 3 holds when tracking starts. Its duration comes from a peak-speed cap.

May import: ``numpy``, ``plant``'s public API, and ``control``'s own modules.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from plant import PatientProfile, Robot, human_loads

from .base import RefSample
from .trajectories import Piecewise, Quintic, Trajectory, TrajectoryError

__all__ = [
    "DEFAULT_APPROACH_SPEED",
    "DEFAULT_PATIENT_ACCELERATION",
    "Approach",
    "LimitKind",
    "LimitViolation",
    "Limits",
    "RateRamp",
    "RefSample",
    "ReferenceRejected",
    "ValidationReport",
    "approach",
    "check_reference",
    "patient_model",
    "prepare_session_reference",
    "validate_reference",
]

Vec = npt.NDArray[np.float64]

PAUSE_RAMP_S = 0.25
"""How long a paused reference takes to come to rest, and a resumed one to be back on
the clock [s] [E]: a reference stopped within one period steps its velocity, and the
controller's velocity gains turn the step into a torque spike (measured on main, a
passive elbow flexion paused mid-stroke: |Δτ| of 15.2 N·m in one period on J2 and
12.3 N·m on J4, against at most 2.3 and 0.9 N·m a period while it ran)."""

DEFAULT_APPROACH_SPEED = math.radians(20.0)
"""Peak joint speed of the approach move [rad/s] [E]: gentler than any exercise."""

DEFAULT_PATIENT_ACCELERATION = math.radians(360.0)
"""Default per-joint acceleration limit of a patient's ROM [rad/s²] [E] (plant.md is
silent; every built-in exercise stays under 150°/s²)."""

LimitKind = Literal[
    "finite", "lower position", "upper position", "velocity", "acceleration", "torque"
]

_UNITS = {
    "finite": "",
    "lower position": "rad",
    "upper position": "rad",
    "velocity": "rad/s",
    "acceleration": "rad/s²",
    "torque": "N·m",
}


class ReferenceRejected(TrajectoryError):
    """A reference breaks a limit; ``violations`` says which joint, which limit, when."""

    def __init__(self, violations: tuple[LimitViolation, ...]) -> None:
        self.violations = violations
        super().__init__("reference rejected: " + "; ".join(str(v) for v in violations))


@dataclass(frozen=True)
class Limits:
    """Per-joint limits ``(n,)``: positions [rad], velocity [rad/s], acceleration
    [rad/s²], torque [N·m]. ``inf`` means unchecked.

    Build the device's with :meth:`from_robot` and a patient's ROM with
    :meth:`for_patient`, which is never looser than the device.
    """

    lower: Vec
    upper: Vec
    velocity: Vec
    acceleration: Vec
    effort: Vec

    def __post_init__(self) -> None:
        n = np.asarray(self.lower).size
        for name in ("lower", "upper", "velocity", "acceleration", "effort"):
            v = np.array(getattr(self, name), dtype=float).reshape(-1)
            if v.shape != (n,) or np.any(np.isnan(v)):
                raise TrajectoryError(f"limit {name} must be ({n},) and not NaN, got {v}")
            object.__setattr__(self, name, v)
        bad = np.flatnonzero(~(self.lower < self.upper))
        if bad.size:
            j = int(bad[0])
            raise TrajectoryError(
                f"J{j + 1} lower limit {self.lower[j]:.4g} rad is not below "
                f"the upper limit {self.upper[j]:.4g} rad"
            )
        for name in ("velocity", "acceleration", "effort"):
            if np.any(getattr(self, name) <= 0.0):
                raise TrajectoryError(f"{name} limits must be > 0")

    @property
    def n(self) -> int:
        return int(self.lower.size)

    @classmethod
    def from_robot(cls, robot: Robot, acceleration: npt.ArrayLike | None = None) -> Limits:
        """The device's limits (URDF); the device has no acceleration limit by default."""
        acc = np.full(robot.n, np.inf) if acceleration is None else acceleration
        return cls(
            robot.lower.copy(),
            robot.upper.copy(),
            robot.velocity_limit.copy(),
            np.broadcast_to(np.asarray(acc, float), (robot.n,)).copy(),
            robot.effort.copy(),
        )

    @classmethod
    def for_patient(
        cls,
        robot: Robot,
        lower: npt.ArrayLike | None = None,
        upper: npt.ArrayLike | None = None,
        velocity: npt.ArrayLike | None = None,
        acceleration: npt.ArrayLike | None = None,
    ) -> Limits:
        """A patient's ROM [rad, rad/s, rad/s²], intersected with the device's limits.

        Unset entries fall back to the device (acceleration to
        :data:`DEFAULT_PATIENT_ACCELERATION`); a value looser than the device's is
        tightened to the device's (a ROM is at least as tight as the device).
        """
        dev = cls.from_robot(robot)
        n = robot.n

        def pick(v: npt.ArrayLike | None, default: Vec) -> Vec:
            return default if v is None else np.broadcast_to(np.asarray(v, float), (n,)).copy()

        acc = pick(acceleration, np.full(n, DEFAULT_PATIENT_ACCELERATION))
        return cls(
            np.maximum(pick(lower, dev.lower), dev.lower),
            np.minimum(pick(upper, dev.upper), dev.upper),
            np.minimum(pick(velocity, dev.velocity), dev.velocity),
            np.minimum(acc, dev.acceleration),
            dev.effort,
        )

    def tightened(self, other: Limits) -> Limits:
        """The element-wise tighter of ``self`` and ``other``."""
        return Limits(
            np.maximum(self.lower, other.lower),
            np.minimum(self.upper, other.upper),
            np.minimum(self.velocity, other.velocity),
            np.minimum(self.acceleration, other.acceleration),
            np.minimum(self.effort, other.effort),
        )


@dataclass(frozen=True)
class LimitViolation:
    """The first time joint ``joint`` (1-based) breaks limit ``limit``.

    ``limit == "finite"`` means the reference itself is NaN/Inf there. ``value`` is
    the reference's value there (signed for positions, magnitude for the rest),
    ``bound`` the limit, both in ``unit``; ``t`` [s] on the reference's clock.
    """

    joint: int
    limit: LimitKind
    t: float
    value: float
    bound: float

    @property
    def unit(self) -> str:
        return _UNITS[self.limit]

    def __str__(self) -> str:
        u = self.unit
        if self.limit == "finite" or not math.isfinite(self.value):
            return f"J{self.joint} reference is not finite at t = {self.t:.2f} s"
        if self.limit == "lower position":
            return (
                f"J{self.joint} position {self.value:.3g} {u} is below the lower limit "
                f"{self.bound:.3g} {u} at t = {self.t:.2f} s"
            )
        if self.limit == "upper position":
            return (
                f"J{self.joint} position {self.value:.3g} {u} exceeds the upper limit "
                f"{self.bound:.3g} {u} at t = {self.t:.2f} s"
            )
        return (
            f"J{self.joint} {self.limit} {self.value:.3g} {u} exceeds "
            f"{self.bound:.3g} {u} at t = {self.t:.2f} s"
        )


@dataclass(frozen=True)
class ValidationReport:
    """All violations (first occurrence per joint and limit, in time order)."""

    violations: tuple[LimitViolation, ...]
    peak_speed: Vec  # (n,) [rad/s]
    peak_acceleration: Vec  # (n,) [rad/s²]
    peak_torque: Vec | None  # (n,) [N·m] predicted, or None if not checked
    dt: float  # [s] grid step used

    @property
    def ok(self) -> bool:
        return not self.violations

    def raise_if_failed(self) -> None:
        if self.violations:
            raise ReferenceRejected(self.violations)

    def __str__(self) -> str:
        if self.ok:
            return "reference within limits"
        return "; ".join(str(v) for v in self.violations)


def patient_model(robot: Robot, patient: PatientProfile | None) -> Robot:
    """The robot carrying ``patient``'s arm (Winter's segments): the torque-check model.

    For a robot that cannot carry loads (the seed's closed-form 2-DoF arm) or with no
    patient, the robot itself.
    """
    params = robot.meta.get("params")
    if patient is None or params is None or robot.n != 7:
        return robot
    return robot.with_loads(human_loads(params, patient), f"{robot.name}+patient")  # type: ignore[arg-type]


def _first(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    """Per column, the first row where ``mask`` is true, or -1."""
    hit = mask.any(axis=0)
    return np.where(hit, mask.argmax(axis=0), -1)


def validate_reference(
    traj: Trajectory,
    limits: Limits,
    model: Robot | None = None,
    dt: float = 0.005,
    tol: float = 1e-9,
) -> ValidationReport:
    """Check ``traj`` on a grid of step ``dt`` [s] (plus both ends) against ``limits``.

    With ``model`` (e.g. :func:`patient_model`), the predicted torque
    ``model.inverse_dynamics(q, q̇, q̈)`` is checked against ``limits.effort``.
    ``tol`` is a slack on every comparison (a reference that *touches* a limit passes).
    """
    if traj.n != limits.n:
        raise TrajectoryError(f"reference has {traj.n} joints, limits have {limits.n}")
    ts = traj.grid(dt)
    q, qd, qdd = traj.evaluate(ts)
    found: list[LimitViolation] = []

    def scan(kind: LimitKind, values: Vec, bound: Vec, bad: npt.NDArray[np.bool_]) -> None:
        for j, k in enumerate(_first(bad)):
            if k >= 0:
                found.append(
                    LimitViolation(j + 1, kind, float(ts[k]), float(values[k, j]), float(bound[j]))
                )

    finite = np.isfinite(q) & np.isfinite(qd) & np.isfinite(qdd)
    scan("finite", q, np.zeros(traj.n), ~finite)
    scan("lower position", q, limits.lower, finite & (q < limits.lower - tol))
    scan("upper position", q, limits.upper, finite & (q > limits.upper + tol))
    aqd, aqdd = np.abs(qd), np.abs(qdd)
    scan("velocity", aqd, limits.velocity, finite & (aqd > limits.velocity + tol))
    scan("acceleration", aqdd, limits.acceleration, finite & (aqdd > limits.acceleration + tol))
    peak_tau = None
    if model is not None:
        if model.n != traj.n:
            raise TrajectoryError(f"torque model has {model.n} joints, reference {traj.n}")
        tau = np.full_like(q, np.nan)
        for k in np.flatnonzero(finite.all(axis=1)):
            tau[k] = model.inverse_dynamics(q[k], qd[k], qdd[k])
        atau = np.abs(tau)
        scan("torque", atau, limits.effort, np.isfinite(atau) & (atau > limits.effort + tol))
        peak_tau = np.nanmax(atau, axis=0) if np.isfinite(atau).any() else np.full(traj.n, np.nan)
    found.sort(key=lambda v: (v.t, v.joint))
    with np.errstate(invalid="ignore"):
        return ValidationReport(
            tuple(found),
            np.nanmax(np.where(finite, aqd, np.nan), axis=0),
            np.nanmax(np.where(finite, aqdd, np.nan), axis=0),
            peak_tau,
            float(ts[1] - ts[0]) if ts.size > 1 else 0.0,
        )


def check_reference(
    traj: Trajectory, limits: Limits, model: Robot | None = None, dt: float = 0.005
) -> ValidationReport:
    """:func:`validate_reference`, raising :class:`ReferenceRejected` on any violation."""
    report = validate_reference(traj, limits, model, dt)
    report.raise_if_failed()
    return report


# ---------------------------------------------------------------------- approach


class Approach(Piecewise):
    """The approach move followed by the exercise, as one reference.

    ``move`` is the approach alone (one or two segments); ``approach_duration`` [s] is
    when the exercise starts on this reference's clock.
    """

    def __init__(self, moves: Sequence[Trajectory], exercise: Trajectory) -> None:
        super().__init__([*moves, exercise])
        self.move = Piecewise(moves)
        self.exercise = exercise
        self.approach_duration = self.move.duration
        self.extrapolates = exercise.extrapolates

    def _eval(self, t: Vec) -> tuple[Vec, Vec, Vec]:
        split = self.approach_duration
        if self.extrapolates and t.size and float(t.max()) > self.duration:
            after = t > split
            q, qd, qdd = (np.empty((t.size, self.n)) for _ in range(3))
            q[~after], qd[~after], qdd[~after] = super()._eval(t[~after])
            q[after], qd[after], qdd[after] = self.exercise._eval(t[after] - split)
            return q, qd, qdd
        return super()._eval(t)


def _blend(q1: Vec, v1: Vec, a1: Vec, duration: float) -> Quintic:
    """From rest to the moving state ``(q1, v1, a1)``, with the least jerk.

    The quintic from ``(q_b, 0, 0)`` to ``(q1, v1, a1)`` whose start ``q_b`` is free:
    minimising ``∫ jerk²`` over ``h = q1 − q_b`` gives ``h = v1 T/2 − a1 T²/12`` (then
    the quintic term vanishes: the blend is a quartic, ``|q̈| ≤ |a1|`` when v1 = 0).
    """
    qb = q1 - (0.5 * v1 * duration - a1 * duration**2 / 12.0)
    return Quintic(qb, q1, duration, v1=v1, a1=a1)


def approach(
    exercise: Trajectory,
    q_measured: npt.ArrayLike,
    qd_measured: npt.ArrayLike | None = None,
    peak_speed: float = DEFAULT_APPROACH_SPEED,
    min_duration: float = 1.0,
) -> Approach:
    """Min-jerk move from the measured pose to the exercise start, then the exercise.

    The move is the quintic from ``(q_measured, q̇0, 0)`` (``q̇0 = qd_measured``,
    default 0: the arm starts at rest) to the exercise's start ``q(0)``, at rest.
    Its duration is the rest-to-rest value ``T = 1.875 max|Δq| / peak_speed`` (at
    least ``min_duration`` [s]), lengthened by 10 % steps until its peak speed is
    within ``peak_speed`` [rad/s] (or ``|q̇0|``, which it cannot lower).

    If the exercise does not start at rest (the seed's steps start with
    ``q̈d(0) ≠ 0``), a long quintic straight onto its moving state would overshoot
    wildly (the end acceleration acts over the whole move), so the move ends at rest
    at ``q_b`` and a short least-jerk blend (:func:`_blend`, ≤ 1 s, shortened until
    it respects the cap) takes ``(q_b, 0, 0)`` onto ``(q, q̇, q̈)(0)``. Either way the
    joined reference is C² at every junction.
    """
    q0 = np.array(q_measured, dtype=float).reshape(-1)
    if q0.shape != (exercise.n,) or not np.all(np.isfinite(q0)):
        raise TrajectoryError(f"measured pose must be finite ({exercise.n},), got {q0}")
    v0 = np.zeros(exercise.n) if qd_measured is None else np.asarray(qd_measured, float)
    if v0.shape != (exercise.n,) or not np.all(np.isfinite(v0)):
        raise TrajectoryError(f"measured velocity must be finite ({exercise.n},), got {v0}")
    if not (math.isfinite(peak_speed) and peak_speed > 0.0):
        raise TrajectoryError(f"peak_speed must be > 0 rad/s, got {peak_speed!r}")
    q1, v1, a1 = exercise.evaluate(0.0)
    moves: list[Trajectory] = []
    if np.any(v1 != 0.0) or np.any(a1 != 0.0):
        cap_b = max(peak_speed, float(np.max(np.abs(v1))))
        tb = 1.0
        blend = _blend(q1, v1, a1, tb)
        while float(np.max(blend.peak_speed(dt=tb / 200.0))) > cap_b and tb > 0.1:
            tb *= 0.8
            blend = _blend(q1, v1, a1, tb)
        moves.append(blend)
        q1 = blend.start
    cap = max(peak_speed, float(np.max(np.abs(v0))))
    T = max(min_duration, 1.875 * float(np.max(np.abs(q1 - q0))) / peak_speed)
    for _ in range(60):
        move = Quintic(q0, q1, T, v0=v0)
        if float(np.max(move.peak_speed(dt=T / 400.0))) <= cap * (1.0 + 1e-9):
            break
        T *= 1.1
    else:  # pragma: no cover - a rest-ending quintic always slows down with T
        raise TrajectoryError(f"no approach duration keeps the speed under {cap:.3g} rad/s")
    moves.insert(0, move)
    return Approach(moves, exercise)


def prepare_session_reference(
    exercise: Trajectory,
    q_measured: npt.ArrayLike,
    limits: Limits,
    model: Robot | None = None,
    peak_speed: float = DEFAULT_APPROACH_SPEED,
) -> Approach:
    """Approach + exercise, checked against ``limits`` (raises :class:`ReferenceRejected`)."""
    ref = approach(exercise, q_measured, peak_speed=peak_speed)
    check_reference(ref, limits, model)
    return ref


@dataclass(frozen=True)
class RateRamp:
    """A smooth change of the rate at which a trajectory ``θ(τ)`` is played, from
    ``r0`` to ``r1`` over ``duration`` [s], from loop time ``t0`` [s] and trajectory time
    ``tau0`` [s]. With ``x = (t − t0) / duration`` in [0, 1] and ``S`` the quintic
    smoothstep ``10x³ − 15x⁴ + 6x⁵`` (``S' = S'' = 0`` at both ends)::

        r(t) = r0 + (r1 − r0) S(x),   ṙ = (r1 − r0) S'(x) / duration
        τ(t) = τ0 + duration (r0 x + (r1 − r0) ∫₀ˣ S),   ∫₀¹ S = 1/2

    and the reference is ``q = θ(τ)``, ``q̇ = r θ'(τ)``, ``q̈ = r² θ''(τ) + ṙ θ'(τ)``
    (:meth:`sample`): on the trajectory's own path, continuous in position, velocity and
    acceleration at both ends when ``r0`` is the rate in force. A pause is ``r1 = 0``:
    the reference comes to rest ``duration · r0 / 2`` of trajectory time further on; a
    resume is ``r1 = 1``.
    """

    t0: float
    tau0: float
    r0: float
    r1: float
    duration: float = PAUSE_RAMP_S

    def at(self, t: float) -> tuple[float, float, float, bool]:
        """``(τ, r, ṙ, over)`` at loop time ``t`` [s]; after the ramp, its end values."""
        x = min(1.0, max(0.0, (t - self.t0) / self.duration))
        d = self.r1 - self.r0
        x2 = x * x
        smooth = x2 * x * (10.0 + x * (-15.0 + 6.0 * x))
        integral = x2 * x2 * (2.5 + x * (-3.0 + x))
        slope = 30.0 * x2 * (1.0 - x) ** 2 / self.duration
        tau = self.tau0 + self.duration * (self.r0 * x + d * integral)
        if x >= 1.0:  # its end rate exactly (r0 + d · 1 may round off it)
            return tau, self.r1, 0.0, True
        return tau, self.r0 + d * smooth, d * slope, False

    @staticmethod
    def sample(raw: RefSample, rate: float, rate_dot: float) -> RefSample:
        """``raw`` (``θ, θ', θ''`` at τ, each (n,)) played at ``rate``: a new sample."""
        return RefSample(raw.q.copy(), rate * raw.qd, rate * rate * raw.qdd + rate_dot * raw.qd)
