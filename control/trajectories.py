"""Reference trajectories with analytic derivatives, and the exercise library.

A :class:`Trajectory` gives the desired joint position, velocity and acceleration
``q (n,) [rad]``, ``q̇ (n,) [rad/s]``, ``q̈ (n,) [rad/s²]`` at a time ``t`` [s] in
``[0, duration]``, either one instant (:meth:`Trajectory.sample` → ``RefSample``) or a
whole time grid at once (:meth:`Trajectory.evaluate` → three ``(m, n)`` arrays). Every
derivative is the exact derivative of the position formula (no finite differences).
Outside ``[0, duration]`` a trajectory holds its end pose at rest (q̇ = q̈ = 0), except
the seed's exponential steps, whose formula is defined for every ``t ≥ 0``.

Building blocks:

- :class:`Quintic` — the minimum-jerk polynomial between two states ``(q, q̇, q̈)``;
  :func:`min_jerk` is the rest-to-rest case ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵``
  (Flash & Hogan 1985), peak speed ``1.875 |Δq| / T``;
- :class:`Stroke` — rest-to-rest with a chosen profile: ``"min-jerk"`` or ``"cruise"``
  (min-jerk *velocity* blends of ``ramp·T`` into and out of a constant-speed cruise;
  peak speed ``|Δq| / ((1 − ramp) T)``, 1.33 |Δq|/T for ramp = 1/4);
- :class:`Piecewise` — segments played one after the other; :func:`strokes`,
  :func:`there_and_back` and :func:`oscillation` build cyclic exercises from it;
- :class:`CubicSpline` — C² waypoint interpolation (clamped or natural), numpy only;
- :class:`ExponentialSteps` — ``q = c + Σ a_k e^(−b_k t)`` (the seed's eqs 51-52);
- :class:`TimeScaled` (speed ``s``: ``q(s t)``, ``s q'``, ``s² q''``) and
  :class:`Repeated` (N repetitions of a closed cycle).

The exercise library (``plant.md``) is :data:`EXERCISES`, built with
:func:`make_exercise`. Joints an exercise does not name sit at a rest posture
(:data:`REST_DEG`; per-exercise overrides are documented in each builder):

- J1 = 0 (arm in the sagittal plane), J2 = 0 (upper arm along the trunk), J3 = 0,
  **J4 = 90°** (elbow at a right angle, forearm horizontal and forward — the
  clinical neutral for shoulder rotation, pronation/supination and wrist work, and
  away from the J3/J5 axis alignment at J4 = 0, a kinematic singularity),
  J5 = J6 = J7 = 0 (neutral forearm and wrist).

May import: ``numpy``, ``plant``'s public API, and ``control.base``.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np
import numpy.typing as npt

from plant import Robot

from .base import ControlError, RefSample

__all__ = [
    "CARTESIAN_SQUARE_CENTER_DEG",
    "EXERCISES",
    "MAX_EXERCISE_SPEED_DEG_S",
    "REST_DEG",
    "CartesianSquare",
    "CubicSpline",
    "ExerciseSpec",
    "ExponentialSteps",
    "Hold",
    "Piecewise",
    "Quintic",
    "Repeated",
    "Stroke",
    "TimeScaled",
    "Trajectory",
    "TrajectoryError",
    "UnknownExercise",
    "cartesian_square",
    "make_exercise",
    "min_jerk",
    "oscillation",
    "rest_posture",
    "seed_steps",
    "strokes",
    "there_and_back",
]

Vec = npt.NDArray[np.float64]
Mat = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike

REST_DEG: tuple[float, ...] = (0.0, 0.0, 0.0, 90.0, 0.0, 0.0, 0.0)
"""Rest posture of the 7-DoF arm [deg] for the joints an exercise does not name."""

MAX_EXERCISE_SPEED_DEG_S = 45.0
"""Peak joint speed of every built-in exercise at speed 1 (``plant.md``) [deg/s]."""

CARTESIAN_SQUARE_CENTER_DEG: tuple[float, ...] = (0.0, 40.0, 0.0, 90.0, 0.0, 0.0, 0.0)
"""Posture [deg] whose handle position is the centre of the Cartesian square."""


class TrajectoryError(ControlError, ValueError):
    """A trajectory cannot be built as asked (shapes, times, closure, unknown id)."""


class UnknownExercise(TrajectoryError, KeyError):
    """:func:`make_exercise` was asked for an id it does not know."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0]) if self.args else ""


def _vec(x: ArrayLike, n: int | None = None, name: str = "value") -> Vec:
    v = np.array(x, dtype=float).reshape(-1)
    if n is not None and v.shape != (n,):
        raise TrajectoryError(f"{name} has shape {v.shape}, expected ({n},)")
    if not np.all(np.isfinite(v)):
        raise TrajectoryError(f"{name} must be finite, got {v.tolist()}")
    return v


def _positive(x: float, name: str) -> float:
    x = float(x)
    if not (math.isfinite(x) and x > 0.0):
        raise TrajectoryError(f"{name} must be a positive finite number, got {x!r}")
    return x


# ---------------------------------------------------------------------------- base


class Trajectory(ABC):
    """Desired ``q, q̇, q̈`` over ``[0, duration]``; subclasses implement :meth:`_eval`.

    ``_eval(t)`` receives a 1-D array of times already clipped to ``[0, duration]``
    and returns ``(q, q̇, q̈)``, each ``(m, n)``, with exact derivatives.
    """

    n: int
    duration: float  # [s]
    #: whether the formula is valid after ``duration`` (otherwise: hold at rest)
    extrapolates: bool = False

    @abstractmethod
    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]: ...

    def evaluate(self, t: ArrayLike) -> tuple[Mat, Mat, Mat]:
        """``(q, q̇, q̈)`` at the times ``t`` [s]: ``(m, n)`` each, or ``(n,)`` for scalar t."""
        ta = np.asarray(t, dtype=float)
        scalar = ta.ndim == 0
        ta = ta.reshape(-1)
        hi = np.inf if self.extrapolates else self.duration
        tc = np.clip(ta, 0.0, hi)
        q, qd, qdd = self._eval(tc)
        outside = (ta < 0.0) | (ta > hi)
        if outside.any():
            qd = qd.copy()
            qdd = qdd.copy()
            qd[outside] = 0.0
            qdd[outside] = 0.0
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def sample(self, t: float) -> RefSample:
        """The reference at one instant ``t`` [s]."""
        q, qd, qdd = self.evaluate(float(t))
        return RefSample(q, qd, qdd)

    def grid(self, dt: float = 0.01) -> Vec:
        """A uniform time grid over ``[0, duration]`` including both ends [s]."""
        m = max(math.ceil(self.duration / _positive(dt, "dt") - 1e-9), 1)
        return np.linspace(0.0, self.duration, m + 1)

    @property
    def start(self) -> Vec:
        """``q(0)`` (n,) [rad]."""
        return self.evaluate(0.0)[0]

    @property
    def end(self) -> Vec:
        """``q(duration)`` (n,) [rad]."""
        return self.evaluate(self.duration)[0]

    def is_closed(self, tol: float = 1e-9, acc_tol: float | None = None) -> bool:
        """Whether the end state equals the start state: ``q``, ``q̇`` within ``tol``
        [rad, rad/s], ``q̈`` within ``acc_tol`` [rad/s²] (default ``tol``)."""
        a = self.evaluate(0.0)
        b = self.evaluate(self.duration)
        tols = (tol, tol, tol if acc_tol is None else acc_tol)
        return all(float(np.max(np.abs(x - y))) <= tl for x, y, tl in zip(a, b, tols, strict=True))

    def peak_speed(self, dt: float = 0.005) -> Vec:
        """Largest ``|q̇|`` per joint (n,) [rad/s] on a grid of step ``dt``."""
        return np.max(np.abs(self.evaluate(self.grid(dt))[1]), axis=0)


# ------------------------------------------------------------------ polynomials


class Quintic(Trajectory):
    """Minimum-jerk move between two states (a quintic in ``τ = t / T``).

    Given ``(q0, v0, a0)`` at ``t = 0`` and ``(q1, v1, a1)`` at ``t = T``, the unique
    quintic ``q(τ) = Σ c_k τ^k`` matching all six conditions is the minimum-jerk
    path between them (Flash & Hogan 1985). In normalised time (``h = q1 − q0``,
    velocities scaled by ``T``, accelerations by ``T²``)::

        c3 = 10h − 6v0 − 4v1 − 1.5a0 + 0.5a1
        c4 = −15h + 8v0 + 7v1 + 1.5a0 − a1
        c5 = 6h − 3v0 − 3v1 − 0.5a0 + 0.5a1
    """

    def __init__(
        self,
        q0: ArrayLike,
        q1: ArrayLike,
        duration: float,
        v0: ArrayLike | None = None,
        v1: ArrayLike | None = None,
        a0: ArrayLike | None = None,
        a1: ArrayLike | None = None,
    ) -> None:
        p0 = _vec(q0, name="q0")
        n = p0.size
        p1 = _vec(q1, n, "q1")
        T = _positive(duration, "duration")
        z = np.zeros(n)
        w0 = z if v0 is None else _vec(v0, n, "v0")
        w1 = z if v1 is None else _vec(v1, n, "v1")
        b0 = z if a0 is None else _vec(a0, n, "a0")
        b1 = z if a1 is None else _vec(a1, n, "a1")
        self.n, self.duration = n, T
        h = p1 - p0
        V0, V1, A0, A1 = w0 * T, w1 * T, b0 * T * T, b1 * T * T
        self._c = np.stack(
            [
                p0,
                V0,
                0.5 * A0,
                10 * h - 6 * V0 - 4 * V1 - 1.5 * A0 + 0.5 * A1,
                -15 * h + 8 * V0 + 7 * V1 + 1.5 * A0 - A1,
                6 * h - 3 * V0 - 3 * V1 - 0.5 * A0 + 0.5 * A1,
            ]
        )  # (6, n), in normalised time

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        T = self.duration
        tau = (t / T)[:, None]  # (m, 1)
        c = self._c
        q = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        dq = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
        ddq = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
        return q, dq / T, ddq / (T * T)


def min_jerk(q0: ArrayLike, q1: ArrayLike, duration: float) -> Quintic:
    """Rest-to-rest minimum jerk: ``q0 + (q1 − q0)(10τ³ − 15τ⁴ + 6τ⁵)``."""
    return Quintic(q0, q1, duration)


Profile = Literal["min-jerk", "cruise"]


def _cruise_profile(tau: Vec, ramp: float) -> tuple[Vec, Vec, Vec]:
    """Normalised rest-to-rest ``σ(τ)``, ``σ'``, ``σ''`` with min-jerk velocity blends.

    Velocity ``σ' = V S(u)`` during the ramp ``τ ∈ [0, f]`` (``u = τ/f``,
    ``S = 10u³ − 15u⁴ + 6u⁵``), then ``V = 1/(1 − f)`` at cruise, mirrored at the
    end; so ``σ(0) = 0``, ``σ(1) = 1`` and ``σ' = σ'' = 0`` at both ends (C² joins).
    """
    f = ramp
    V = 1.0 / (1.0 - f)
    tau = np.asarray(tau, dtype=float)

    def up(x: Vec) -> tuple[Vec, Vec, Vec]:
        u = x / f
        s = V * f * u**4 * (2.5 - 3.0 * u + u * u)
        ds = V * u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
        dds = (V / f) * 30.0 * u * u * (1.0 - u) ** 2
        return s, ds, dds

    mirror = tau > 0.5
    x = np.where(mirror, 1.0 - tau, tau)  # in [0, 0.5]
    ramp_part = x < f
    xr = np.minimum(x, f)
    s_r, ds_r, dds_r = up(xr)
    s = np.where(ramp_part, s_r, 0.5 * V * f + V * (x - f))
    ds = np.where(ramp_part, ds_r, V)
    dds = np.where(ramp_part, dds_r, 0.0)
    s = np.where(mirror, 1.0 - s, s)
    dds = np.where(mirror, -dds, dds)
    return s, ds, dds


class Stroke(Trajectory):
    """Rest-to-rest move ``q0 → q1`` in ``duration`` with a chosen profile.

    - ``"min-jerk"``: ``10τ³ − 15τ⁴ + 6τ⁵``; peak speed ``1.875 |Δq| / T``;
    - ``"cruise"``: constant speed between min-jerk velocity blends of ``ramp · T``
      each; peak speed ``|Δq| / ((1 − ramp) T)``, peak acceleration
      ``1.875 |Δq| / ((1 − ramp) ramp T²)``. Used where a min-jerk stroke would
      exceed the 45°/s cap at the cycle time ``plant.md`` asks for.

    Both start and end with ``q̇ = q̈ = 0``, so strokes chain into C² cycles.
    """

    def __init__(
        self,
        q0: ArrayLike,
        q1: ArrayLike,
        duration: float,
        profile: Profile = "min-jerk",
        ramp: float = 0.25,
    ) -> None:
        self.q0 = _vec(q0, name="q0")
        self.n = self.q0.size
        self.q1 = _vec(q1, self.n, "q1")
        self.duration = _positive(duration, "duration")
        if profile not in ("min-jerk", "cruise"):
            raise TrajectoryError(f"profile must be 'min-jerk' or 'cruise', not {profile!r}")
        if profile == "cruise" and not 0.0 < ramp <= 0.5:
            raise TrajectoryError(f"ramp must be in (0, 0.5], got {ramp!r}")
        self.profile, self.ramp = profile, float(ramp)

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        T = self.duration
        tau = t / T
        if self.profile == "min-jerk":
            s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
            ds = 30.0 * tau * tau * (1.0 - tau) ** 2
            dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
        else:
            s, ds, dds = _cruise_profile(tau, self.ramp)
        h = self.q1 - self.q0
        return (
            self.q0 + s[:, None] * h,
            (ds / T)[:, None] * h,
            (dds / (T * T))[:, None] * h,
        )


class Hold(Trajectory):
    """Stay at ``q`` (n,) [rad] for ``duration`` [s]."""

    def __init__(self, q: ArrayLike, duration: float) -> None:
        self.q = _vec(q, name="q")
        self.n = self.q.size
        self.duration = _positive(duration, "duration")

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        m = t.size
        z = np.zeros((m, self.n))
        return np.broadcast_to(self.q, (m, self.n)).copy(), z, z.copy()


# ------------------------------------------------------------------ composition


class Piecewise(Trajectory):
    """Segments played back to back; segment k starts when segment k − 1 ends.

    Positions must join (``|Δq| ≤ join_tol`` [rad]); velocity and acceleration
    continuity are the segments' business (rest-to-rest strokes join C²; the
    approach segment of ``control.references`` matches the exercise's start state).
    """

    def __init__(self, segments: Sequence[Trajectory], join_tol: float = 1e-9) -> None:
        if not segments:
            raise TrajectoryError("Piecewise needs at least one segment")
        self.segments = tuple(segments)
        self.n = self.segments[0].n
        for k, seg in enumerate(self.segments):
            if seg.n != self.n:
                raise TrajectoryError(f"segment {k} has {seg.n} joints, expected {self.n}")
        for k in range(1, len(self.segments)):
            gap = float(np.max(np.abs(self.segments[k - 1].end - self.segments[k].start)))
            if gap > join_tol:
                raise TrajectoryError(
                    f"segment {k} starts {gap:.3g} rad away from where segment {k - 1} ends"
                )
        ends = np.cumsum([s.duration for s in self.segments])
        self.starts: Vec = np.concatenate([[0.0], ends[:-1]])  # [s]
        self.duration = float(ends[-1])
        self._starts_list = self.starts.tolist()

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        if t.size == 1:  # the 1 kHz path: one segment, no masks
            k = max(bisect.bisect_right(self._starts_list, float(t[0])) - 1, 0)
            return self.segments[k]._eval(np.minimum(t - self.starts[k], self.segments[k].duration))
        m = t.size
        q, qd, qdd = (np.empty((m, self.n)) for _ in range(3))
        idx = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, None)
        for k, seg in enumerate(self.segments):
            sel = idx == k
            if sel.any():
                local = np.minimum(t[sel] - self.starts[k], seg.duration)
                q[sel], qd[sel], qdd[sel] = seg._eval(local)
        return q, qd, qdd


def strokes(
    poses: Sequence[ArrayLike],
    durations: Sequence[float],
    profile: Profile = "min-jerk",
    ramp: float = 0.25,
) -> Piecewise:
    """Rest-to-rest strokes through ``poses`` (k + 1 poses, k durations) — C² overall."""
    if len(poses) != len(durations) + 1:
        raise TrajectoryError(
            f"{len(poses)} poses need {len(poses) - 1} durations, got {len(durations)}"
        )
    return Piecewise(
        [Stroke(poses[i], poses[i + 1], durations[i], profile, ramp) for i in range(len(durations))]
    )


def there_and_back(
    q0: ArrayLike, q1: ArrayLike, duration: float, profile: Profile = "min-jerk"
) -> Piecewise:
    """``q0 → q1 → q0``, each half in ``duration / 2`` (a closed cycle)."""
    T = _positive(duration, "duration")
    return strokes([q0, q1, q0], [T / 2, T / 2], profile)


def oscillation(
    center: ArrayLike,
    amplitude: ArrayLike,
    duration: float,
    profile: Profile = "min-jerk",
) -> Piecewise:
    """``c → c + A → c − A → c`` in ``T/4, T/2, T/4`` (a closed cycle about ``c``)."""
    c = _vec(center, name="center")
    a = _vec(amplitude, c.size, "amplitude")
    T = _positive(duration, "duration")
    return strokes([c, c + a, c - a, c], [T / 4, T / 2, T / 4], profile)


class TimeScaled(Trajectory):
    """``traj`` played at ``speed`` s: ``q(s t)``, ``s q'(s t)``, ``s² q''(s t)``."""

    def __init__(self, traj: Trajectory, speed: float) -> None:
        self.traj = traj
        self.speed = _positive(speed, "speed")
        self.n = traj.n
        self.duration = traj.duration / self.speed
        self.extrapolates = traj.extrapolates

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        s = self.speed
        q, qd, qdd = self.traj._eval(t * s)
        return q, s * qd, (s * s) * qdd


class Repeated(Trajectory):
    """``repetitions`` back-to-back plays of a closed cycle (end state = start state).

    Closed means ``q``, ``q̇`` equal at both ends within ``tol`` and ``q̈`` within
    ``acc_tol`` (default 1e-3 rad/s²: the spline-built Cartesian square ends with
    |q̈| ≈ 2e-5 rad/s², a torque step ``D Δq̈`` of ~1e-5 N·m, far below any
    actuator's resolution).
    """

    def __init__(
        self, traj: Trajectory, repetitions: int, tol: float = 1e-6, acc_tol: float = 1e-3
    ) -> None:
        if not (isinstance(repetitions, int | np.integer) and repetitions >= 1):
            raise TrajectoryError(f"repetitions must be an integer >= 1, got {repetitions!r}")
        if repetitions > 1 and not traj.is_closed(tol, acc_tol):
            raise TrajectoryError(
                "only a closed cycle (end q, q̇, q̈ = start q, q̇, q̈) can be repeated"
            )
        self.traj = traj
        self.repetitions = int(repetitions)
        self.n = traj.n
        self.period = traj.duration
        self.duration = traj.duration * self.repetitions

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        k = np.minimum(np.floor(t / self.period), self.repetitions - 1)
        return self.traj._eval(np.clip(t - k * self.period, 0.0, self.period))


# ------------------------------------------------------------------ splines


class CubicSpline(Trajectory):
    """C² cubic spline through waypoints ``(times (K+1,), points (K+1, n))``.

    Time is measured from the first waypoint. ``bc="clamped"`` imposes the end
    velocities ``v0``, ``v1`` (default 0: start and end at rest; the end
    accelerations are then whatever the spline needs); ``bc="natural"`` imposes
    ``q̈ = 0`` at both ends. Position, velocity and acceleration are continuous at
    every knot; the jerk is piecewise constant. The knot accelerations ``M`` solve
    the usual tridiagonal system (Thomas algorithm, all joints at once) — no scipy.
    """

    def __init__(
        self,
        times: ArrayLike,
        points: ArrayLike,
        bc: Literal["clamped", "natural"] = "clamped",
        v0: ArrayLike | None = None,
        v1: ArrayLike | None = None,
    ) -> None:
        tk = np.asarray(times, dtype=float).reshape(-1)
        y = np.asarray(points, dtype=float)
        if y.ndim == 1:
            y = y[:, None]
        if tk.size < 2 or y.shape[0] != tk.size:
            raise TrajectoryError(
                f"need >= 2 waypoints with one time each; got {tk.size} times, {y.shape[0]} points"
            )
        if not (np.all(np.isfinite(tk)) and np.all(np.isfinite(y))):
            raise TrajectoryError("waypoint times and points must be finite")
        h = np.diff(tk)
        if np.any(h <= 0.0):
            k = int(np.argmax(h <= 0.0))
            raise TrajectoryError(f"waypoint times must increase strictly (at index {k + 1})")
        if bc not in ("clamped", "natural"):
            raise TrajectoryError(f"bc must be 'clamped' or 'natural', not {bc!r}")
        self.n = y.shape[1]
        self.knots: Vec = tk - tk[0]
        self.points: Mat = y.copy()
        self.duration = float(self.knots[-1])
        self.bc = bc
        K = tk.size - 1
        slope = np.diff(y, axis=0) / h[:, None]  # (K, n)
        # tridiagonal system a_i M_{i-1} + b_i M_i + c_i M_{i+1} = r_i, i = 0..K
        a = np.zeros(K + 1)
        b = np.ones(K + 1)
        c = np.zeros(K + 1)
        r = np.zeros((K + 1, self.n))
        a[1:K] = h[:-1] / 6.0
        b[1:K] = (h[:-1] + h[1:]) / 3.0
        c[1:K] = h[1:] / 6.0
        r[1:K] = slope[1:] - slope[:-1]
        if bc == "clamped":
            va = np.zeros(self.n) if v0 is None else _vec(v0, self.n, "v0")
            vb = np.zeros(self.n) if v1 is None else _vec(v1, self.n, "v1")
            b[0], c[0], r[0] = h[0] / 3.0, h[0] / 6.0, slope[0] - va
            a[K], b[K], r[K] = h[-1] / 6.0, h[-1] / 3.0, vb - slope[-1]
        self.M: Mat = _thomas(a, b, c, r)  # (K+1, n) knot accelerations [rad/s²]

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        kn, y, M = self.knots, self.points, self.M
        i = np.clip(np.searchsorted(kn, t, side="right") - 1, 0, kn.size - 2)
        h = (kn[i + 1] - kn[i])[:, None]
        A = (kn[i + 1][:, None] - t[:, None]) / h
        B = 1.0 - A
        yi, yj, Mi, Mj = y[i], y[i + 1], M[i], M[i + 1]
        q = A * yi + B * yj + ((A**3 - A) * Mi + (B**3 - B) * Mj) * (h * h) / 6.0
        qd = (yj - yi) / h - (3.0 * A * A - 1.0) / 6.0 * h * Mi + (3.0 * B * B - 1.0) / 6.0 * h * Mj
        qdd = A * Mi + B * Mj
        return q, qd, qdd


def _thomas(a: Vec, b: Vec, c: Vec, r: Mat) -> Mat:
    """Solve a tridiagonal system (sub ``a``, diag ``b``, super ``c``) for every column."""
    m = b.size
    cp = np.zeros(m)
    dp = np.zeros_like(r)
    cp[0] = c[0] / b[0]
    dp[0] = r[0] / b[0]
    for i in range(1, m):
        den = b[i] - a[i] * cp[i - 1]
        cp[i] = c[i] / den
        dp[i] = (r[i] - a[i] * dp[i - 1]) / den
    x = np.zeros_like(r)
    x[-1] = dp[-1]
    for i in range(m - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]
    return x


# ------------------------------------------------------------------ seed steps


class ExponentialSteps(Trajectory):
    """``q(t) = c + Σ_k a_k e^(−b_k t)``: smooth steps defined for every ``t ≥ 0``."""

    extrapolates = True

    def __init__(
        self, offset: ArrayLike, terms: Sequence[tuple[ArrayLike, float]], duration: float
    ) -> None:
        self.c = _vec(offset, name="offset")
        self.n = self.c.size
        self.a = np.stack([_vec(a, self.n, "amplitude") for a, _ in terms])  # (k, n)
        self.b = np.array([_positive(rate, "rate") for _, rate in terms])  # (k,) [1/s]
        self.duration = _positive(duration, "duration")

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        e = np.exp(-np.outer(t, self.b))  # (m, k)
        q = self.c + e @ self.a
        qd = -(e * self.b) @ self.a
        qdd = (e * self.b**2) @ self.a
        return q, qd, qdd


def seed_steps() -> ExponentialSteps:
    """The seed's 2-DoF reference, eqs 51-52, over 5 s.

    ``θ1d = 0.35 e^(−4t) − 1.4 e^(−t) + 1.25``, ``θ2d = −0.25 e^(−4t) + e^(−t) + 1.25``.
    Starts at ``(0.2, 2.0)`` rad with ``θ̇d(0) = 0`` and ``θ̈d(0) = (4.2, −3.0)`` rad/s².
    """
    return ExponentialSteps([1.25, 1.25], [([0.35, -0.25], 4.0), ([-1.4, 1.0], 1.0)], 5.0)


# ------------------------------------------------------------------ Cartesian square


class CartesianSquare(Trajectory):
    """The handle traces a square in the frontal (Y–Z) plane (the seed's Fig 12).

    Construction:

    1. Handle path: corners ``c + (0, ∓a, ∓a)`` (``a`` = half the side, ``c`` = the
       handle at :data:`CARTESIAN_SQUARE_CENTER_DEG`), visited bottom-lateral →
       bottom-medial → top-medial → top-lateral → back, each side a rest-to-rest
       min-jerk line in ``duration / 4`` (the handle stops at every corner, so the
       Cartesian path is C² and exactly straight between corners).
    2. Joints: IK (``Robot.ik``, damped least squares inside the limits) on a fine
       grid (``knot_dt``), warm-started from the previous knot, with only J1, J2, J4
       free and J3, J5, J6, J7 held at the centre posture: a 3×3 position problem,
       locally unique, so the knots follow one smooth IK branch.
    3. A clamped C² cubic spline through the knots (rest at both ends) gives the
       joint reference with exact, consistent q̇ and q̈; it is checked to stay inside
       the device limits (``TrajectoryError`` otherwise). With the default 25 ms
       knots the handle stays within 1e-9 m of the square (measured 4e-10 m).

    :meth:`handle_target` returns the handle's nominal path (m, 3).
    """

    def __init__(
        self,
        robot: Robot,
        side: float = 0.15,
        duration: float = 16.0,
        center_deg: Sequence[float] = CARTESIAN_SQUARE_CENTER_DEG,
        knot_dt: float = 0.025,
        free_joints: Sequence[int] = (0, 1, 3),
    ) -> None:
        if robot.n != 7:
            raise TrajectoryError(f"the Cartesian square needs the 7-DoF arm, not {robot.name}")
        self.side = _positive(side, "side")
        self.duration = _positive(duration, "duration")
        self.n = robot.n
        q_c = np.radians(_vec(center_deg, self.n, "center_deg"))
        self.center: Vec = robot.fk(q_c, "handle")  # (3,) [m]
        a = 0.5 * self.side
        off = np.array([[-a, -a], [a, -a], [a, a], [-a, a], [-a, -a]])  # (y, z)
        self.corners: Mat = np.column_stack(
            [np.full(5, self.center[0]), self.center[1] + off[:, 0], self.center[2] + off[:, 1]]
        )
        seg = self.duration / 4.0
        self._path = strokes(list(self.corners), [seg] * 4)
        lo, hi = robot.lower.copy(), robot.upper.copy()
        frozen = np.ones(self.n, dtype=bool)
        frozen[list(free_joints)] = False
        lo[frozen] = hi[frozen] = q_c[frozen]
        ts = np.linspace(0.0, self.duration, round(self.duration / knot_dt) + 1)
        xs = self._path.evaluate(ts)[0]
        qs = np.empty((ts.size, self.n))
        q = q_c
        for k, x in enumerate(xs):
            q = robot.ik(x, q, lower=lo, upper=hi, tol=1e-12, restarts=0)
            qs[k] = q
        self.knots_q: Mat = qs
        self._spline = CubicSpline(ts, qs, bc="clamped")
        q_fine = self._spline.evaluate(self.grid(0.005))[0]
        out = (q_fine < robot.lower - 1e-9) | (q_fine > robot.upper + 1e-9)
        if out.any():  # a knot on a limit can make the spline bulge past it
            j = int(np.flatnonzero(out.any(axis=0))[0])
            raise TrajectoryError(f"the Cartesian square leaves J{j + 1}'s limits")

    def _eval(self, t: Vec) -> tuple[Mat, Mat, Mat]:
        return self._spline._eval(t)

    def handle_target(self, t: ArrayLike) -> Mat:
        """The nominal handle position (m, 3) [m] (or (3,) for scalar ``t``)."""
        return self._path.evaluate(t)[0]


def cartesian_square(robot: Robot) -> CartesianSquare:
    """The 16 s, 0.15 m frontal-plane square (see :class:`CartesianSquare`)."""
    return CartesianSquare(robot)


# ------------------------------------------------------------------ exercise library


def rest_posture(**overrides_deg: float) -> Vec:
    """:data:`REST_DEG` with ``J<k>=degrees`` overrides, in radians (7,)."""
    q = list(REST_DEG)
    for key, val in overrides_deg.items():
        if not (key.startswith("J") and key[1:].isdigit() and 1 <= int(key[1:]) <= 7):
            raise TrajectoryError(f"unknown joint {key!r}; use J1..J7")
        q[int(key[1:]) - 1] = float(val)
    return np.radians(q)


def _elbow_flexion(_robot: Robot) -> Trajectory:
    # J4 10° ↔ 100° in 10 s (plant.md: 8-10 s); min-jerk peak 33.75°/s
    return there_and_back(rest_posture(J4=10), rest_posture(J4=100), 10.0)


def _shoulder_flexion(_robot: Robot) -> Trajectory:
    # J2 0° ↔ 90° in 10 s with the elbow nearly straight (J4 = 10°, the elbow
    # exercise's extended end): the classic straight-arm raise, not locked on the
    # J4 = 0 stop; J2's gravity load near 90° is the realistic ~35 N·m (plant.md).
    return there_and_back(rest_posture(J4=10), rest_posture(J2=90, J4=10), 10.0)


def _shoulder_rotation(_robot: Robot) -> Trajectory:
    # J3 0 → +40° → −40° → 0 in 8 s, elbow at 90° (min-jerk peak 37.5°/s)
    return oscillation(rest_posture(), np.radians([0, 0, 40, 0, 0, 0, 0]), 8.0)


def _forearm_pronation(_robot: Robot) -> Trajectory:
    # J5 ±60° in 8 s: min-jerk strokes would peak at 56°/s > 45°/s, so cruise
    # strokes (ramp 1/4): peak 40°/s, peak acceleration 150°/s².
    return oscillation(rest_posture(), np.radians([0, 0, 0, 0, 60, 0, 0]), 8.0, "cruise")


def _wrist_flexion(_robot: Robot) -> Trajectory:
    # J7 ±40° in 6 s: min-jerk would peak at 50°/s, so cruise strokes: 35.6°/s.
    return oscillation(rest_posture(), np.radians([0, 0, 0, 0, 0, 0, 40]), 6.0, "cruise")


def _diagonal_reaching(_robot: Robot) -> Trajectory:
    # reach J1 0→60°, J2 0→75°, J4 90→10° in 6 s, return in 6 s (12 s cycle)
    return there_and_back(rest_posture(), rest_posture(J1=60, J2=75, J4=10), 12.0)


def _drinking(_robot: Robot) -> Trajectory:
    # J2 = 30°, J5 = 45° held; J4 20° → 120° (hand to mouth) → 20° in 10 s
    return there_and_back(
        rest_posture(J2=30, J4=20, J5=45), rest_posture(J2=30, J4=120, J5=45), 10.0
    )


@dataclass(frozen=True)
class ExerciseSpec:
    """One entry of the exercise library."""

    id: str
    name: str
    description: str
    dof: int
    default_duration: float  # [s] one repetition at speed 1
    builder: Callable[[Robot], Trajectory]


def _spec(
    id: str,
    name: str,
    description: str,
    dof: int,
    duration: float,
    builder: Callable[[Robot], Trajectory],
) -> tuple[str, ExerciseSpec]:
    return id, ExerciseSpec(id, name, description, dof, duration, builder)


EXERCISES: Mapping[str, ExerciseSpec] = MappingProxyType(
    dict(
        [
            _spec(
                "elbow-flexion",
                "Elbow flexion/extension",
                "J4 10° ↔ 100°, upper arm along the trunk; min-jerk, 10 s cycle.",
                7,
                10.0,
                _elbow_flexion,
            ),
            _spec(
                "shoulder-flexion",
                "Shoulder vertical flexion",
                "J2 0° ↔ 90° with the elbow nearly straight (J4 10°); min-jerk, 10 s.",
                7,
                10.0,
                _shoulder_flexion,
            ),
            _spec(
                "shoulder-rotation",
                "Shoulder internal/external rotation",
                "J3 0 → +40° → −40° → 0, elbow at 90°; min-jerk, 8 s.",
                7,
                8.0,
                _shoulder_rotation,
            ),
            _spec(
                "forearm-pronation",
                "Forearm pronation/supination",
                "J5 0 → +60° → −60° → 0, elbow at 90°; cruise strokes, 8 s.",
                7,
                8.0,
                _forearm_pronation,
            ),
            _spec(
                "wrist-flexion",
                "Wrist flexion/extension",
                "J7 0 → +40° → −40° → 0, elbow at 90°; cruise strokes, 6 s.",
                7,
                6.0,
                _wrist_flexion,
            ),
            _spec(
                "diagonal-reaching",
                "Diagonal reaching",
                "J1 0→60°, J2 0→75°, J4 90→10° together, and back; min-jerk, 12 s.",
                7,
                12.0,
                _diagonal_reaching,
            ),
            _spec(
                "drinking",
                "Drinking task",
                "J2 30°, J5 45° held; J4 20° → 120° → 20° (hand to mouth); min-jerk, 10 s.",
                7,
                10.0,
                _drinking,
            ),
            _spec(
                "cartesian-square",
                "Cartesian square",
                "Handle traces a 0.15 m square in the frontal plane (IK onto J1, J2, J4), 16 s.",
                7,
                16.0,
                cartesian_square,
            ),
            _spec(
                "seed-2dof-steps",
                "Seed 2-DoF smooth steps",
                "Eqs 51-52 of the seed paper, for the planar two-link arm, 5 s.",
                2,
                5.0,
                lambda _robot: seed_steps(),
            ),
        ]
    )
)
"""Exercise id → :class:`ExerciseSpec` (``plant.md``'s library)."""


def make_exercise(
    exercise_id: str, robot: Robot, speed: float = 1.0, repetitions: int = 1
) -> Trajectory:
    """Build exercise ``exercise_id`` for ``robot``, at ``speed`` × nominal, repeated.

    ``speed`` scales time (0 < speed ≤ 4; derivatives scale by ``speed`` and
    ``speed²``); ``repetitions`` ≥ 1 plays the closed cycle that many times. Validate
    the result against the patient's limits (``control.references``) before running.
    """
    spec = EXERCISES.get(exercise_id)
    if spec is None:
        raise UnknownExercise(
            f"unknown exercise {exercise_id!r}; valid ids: {', '.join(EXERCISES)}"
        )
    if robot.n != spec.dof:
        raise TrajectoryError(
            f"exercise {exercise_id!r} is for a {spec.dof}-DoF arm; {robot.name} has {robot.n}"
        )
    speed = _positive(speed, "speed")
    if speed > 4.0:
        raise TrajectoryError(f"speed must be in (0, 4], got {speed!r}")
    traj = spec.builder(robot)
    if repetitions != 1:
        traj = Repeated(traj, repetitions)
    if speed != 1.0:
        traj = TimeScaled(traj, speed)
    return traj
