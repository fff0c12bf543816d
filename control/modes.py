"""Therapy modes as reference generators (``architecture.md``, "Interfaces").

Each mode turns the measured :class:`plant.JointState` into the next
:class:`~control.base.RefSample` once per control period, so every mode reuses the
same tracking controller and the same safety layer::

    mode.reset(state)                  # at the start of the session
    ref = mode.update(t, dt, state)    # every period → RefSample(q, qd, qdd), (n,) each

Modes (all stay inside a :class:`~control.references.Limits` range of motion):

- :class:`PassiveMode` — follow an exercise trajectory (with its approach segment);
- :class:`ActiveMode` — admittance: the patient's handle force drives a virtual
  mass-damper *in the workspace*, mapped to the joints by damped least squares;
- :class:`AssistiveMode` — progress ``s`` along an exercise advances with the
  patient's effort along the handle's path, with assistance as needed.

Per update the modes do O(n) numpy work (small temporaries only) plus one Jacobian
(active) or two forward kinematics (assistive); their state lives in arrays
allocated once, and each update returns a fresh ``RefSample`` of three (n,) arrays
(safe to keep). Measured on the 7-DoF arm: passive ≈ 30-40 µs, active ≈ 50 µs,
assistive ≈ 75 µs per update. A non-positive ``dt`` (no time passed) returns the
current reference unchanged.

May import: ``numpy``, ``plant``'s public API, and ``control``'s own modules.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from plant import JointState, Robot

from .base import InvalidGain, RefSample
from .references import PAUSE_RAMP_S, Limits, RateRamp
from .trajectories import Trajectory

__all__ = ["ActiveMode", "AssistiveMode", "PassiveMode", "ReferenceGenerator"]

Vec = npt.NDArray[np.float64]
Mat = npt.NDArray[np.float64]


def _check(name: str, value: float, lo: float, hi: float = math.inf) -> float:
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise InvalidGain(f"{name} = {value!r} is outside [{lo}, {hi}]")
    return v


def _force(state: JointState) -> Vec:
    """The handle force (3,) [N]; a non-finite reading counts as no force (hold)."""
    f = state.handle_force
    if f.shape != (3,) or not np.all(np.isfinite(f)):
        return np.zeros(3)
    return f


def _narrowed(n: int, lower: Vec, upper: Vec, old_lower: Vec, old_upper: Vec) -> tuple[Vec, Vec]:
    """``(max(old_lower, lower), min(old_upper, upper))`` (n,) each [rad]; refuses a
    wrong shape or a non-finite value (:class:`InvalidGain`)."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    if lo.shape != (n,) or hi.shape != (n,):
        raise InvalidGain(f"limits need shape ({n},), got {lo.shape} and {hi.shape}")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise InvalidGain("limits must be finite")
    return np.maximum(old_lower, lo), np.minimum(old_upper, hi)


class ReferenceGenerator(ABC):
    """A therapy mode: ``reset(state)`` once, then ``update(t, dt, state)`` per period."""

    n: int

    @abstractmethod
    def reset(self, state: JointState) -> None: ...

    @abstractmethod
    def update(self, t: float, dt: float, state: JointState) -> RefSample: ...

    def tighten(self, lower: Vec, upper: Vec) -> None:
        """Narrow the mode's range of motion for the rest of the session (a ROM edited
        while it runs): ``lower``, ``upper`` (n,) [rad], finite; per joint only the
        narrowing applies (never a widening). Wrong shapes or non-finite values raise
        :class:`~control.base.InvalidGain`.

        This default is for the modes that *play a planned exercise* (passive and
        assistive): they have no walls of their own, and the plan — validated as a whole
        against the ROM it was planned for, in position, velocity and acceleration — is
        neither re-timed nor clipped. Clipping it would put a velocity step (an unbounded
        acceleration) into the reference at the bound and hold the arm against a wall
        while the plan's clock runs on: an exercise nobody validated. If the plan leaves
        the narrowed range, the safety layer's narrowed limits stop the arm where it is
        (a protective stop, with the joint and the range in words). The input is checked
        all the same. :class:`ActiveMode` overrides it: there the ROM is a virtual wall.
        """
        _narrowed(self.n, lower, upper, np.full(self.n, -np.inf), np.full(self.n, np.inf))

    @property
    def done(self) -> bool:
        """Whether the mode has nothing more to do (the exercise is complete)."""
        return False


# ---------------------------------------------------------------------- passive


class PassiveMode(ReferenceGenerator):
    """Follow ``trajectory`` on the session clock: ``θd(t − t_reset)``.

    Build the trajectory with :func:`control.references.approach` so it starts at the
    measured pose, and validate it first.

    With ``dt`` given, the trajectory is tabulated once on the control grid
    (``q, q̇, q̈`` exact at every grid time, one vectorised evaluation) and ``update``
    is a row lookup (~1 µs instead of ~35 µs for a scalar evaluation): the 1 kHz path
    then does no trajectory arithmetic. Times off the grid fall back to evaluation.
    """

    def __init__(self, trajectory: Trajectory, dt: float | None = None) -> None:
        self.trajectory = trajectory
        self.n = trajectory.n
        self.t0 = 0.0  # [s] session time at reset
        self._t = 0.0
        self._dt = dt
        self._table: tuple[Mat, Mat, Mat] | None = None
        if dt is not None:
            grid = np.arange(round(trajectory.duration / dt) + 1) * dt
            q, qd, qdd = trajectory.evaluate(grid)
            self._table = (
                np.ascontiguousarray(q),
                np.ascontiguousarray(qd),
                np.ascontiguousarray(qdd),
            )

    def reset(self, state: JointState) -> None:
        self.t0 = float(state.t)
        self._t = 0.0

    def update(self, t: float, dt: float, state: JointState) -> RefSample:
        self._t = tr = float(t) - self.t0
        table = self._table
        if table is not None and self._dt is not None:
            k = round(tr / self._dt)
            if 0 <= k < table[0].shape[0] and abs(k * self._dt - tr) < 1e-9:
                return RefSample(table[0][k], table[1][k], table[2][k])
        return self.trajectory.sample(tr)

    @property
    def done(self) -> bool:
        return self._t >= self.trajectory.duration


# ---------------------------------------------------------------------- active


class ActiveMode(ReferenceGenerator):
    """Admittance: the handle force drives a virtual mass-damper in the workspace.

    Virtual dynamics of the handle velocity ``v`` (3,) [m/s], world frame::

        m v̇ + b v = F_db            (F_db: F with a radial dead band, saturated)

    integrated semi-implicitly, ``v ← (v + dt F_db / m) / (1 + dt b / m)`` (stable for
    any dt), and capped at ``max_speed``. ``v`` maps to the joints through damped
    least squares on the *free* joints (default J1–J4, shoulder and elbow; forearm
    and wrist hold their posture), at the reference pose ``q_d``::

        q̇_f = J_fᵀ (J_f J_fᵀ + λ² I)⁻¹ v

    Why the workspace rather than joint space (``Jᵀ F``): the handle then moves *in
    the direction it is pushed*, at a speed ``|F| / b`` that does not depend on the
    posture — what a patient and a therapist expect from a "light" robot.

    Then, per joint, in this order:

    1. leash: the reference stays within ``max_lead`` [rad] of the measured arm, per
       joint (it never runs off from an arm that cannot follow);
    2. braking: toward a wall (the ROM bound, below) or the leash, ``|q̇| ≤ √(2 a_b d)``
       with ``d`` the distance left and ``a_b = ½ a_max``, so the reference
       decelerates to rest *at* the bound;
    3. velocity limit: ``q̇`` scaled uniformly so every ``|q̇_i| ≤ v_max,i``;
    4. acceleration limit: the change ``Δq̇`` scaled so every ``|Δq̇_i| ≤ a_max,i dt``;
    5. ``q_d ← clip(q_d + dt q̇, wall_lower, wall_upper)``, ``q̈_d = Δq̇ / dt``.

    While :attr:`hold_still` is set (a rest between repetitions) the handle force is
    taken as none: the virtual velocity decays and the reference brakes to rest.

    If any of 1–5 changed the motion, ``v ← J_f q̇_f`` (anti-windup: the virtual mass
    keeps only the motion the reference actually made, so it does not push on into a
    bound). With no force the
    virtual velocity decays (time constant ``m / b``) and the reference holds still.

    **The walls** of steps 2 and 5 are ``wall_lower``, ``wall_upper`` (n,) [rad]: the
    ROM in force, ``lower``, ``upper`` (n,) [rad] (``limits``' positions, narrowed by
    :meth:`tighten` while the session runs), except where the reference could no
    longer stop before a bound braking at ``a_b``: there the wall is where it does stop,
    ``q_d + max(q̇_d, 0)² / (2 a_b)`` (upper; mirrored for the lower), never beyond
    the previous wall. After every update a wall that stands beyond its bound closes
    behind the reference, ``wall_upper ← max(upper, min(wall_upper, q_d + max(q̇_d,
    0)² / (2 a_b)))``: the reference brakes (at ``a_b``, as toward any bound) to rest as
    close to the new bound as it can, never moves further out, and moves back in only
    where the patient takes it (the robot does not drive the arm back into a range
    narrowed because the movement hurts; ``app.safety`` makes the same choice), the
    wall following it to the bound. There is no step in ``q_d`` and the braking is the
    one toward any bound (``|q̈_d| ≤ a_max``, ``|q̇_d| ≤ v_max``). A joint whose
    narrowed range is empty (``lower > upper``: the new range does not overlap the old
    one) is beyond one bound whatever it does; the same rule holds it (the safety layer
    stops such a session at once: every position is outside).
    """

    def __init__(
        self,
        robot: Robot,
        limits: Limits,
        mass: float = 2.0,  # [kg] virtual mass [E]
        damping: float = 60.0,  # [N·s/m] virtual damping: 10 N → 0.17 m/s [E]
        deadband: float = 1.0,  # [N] radial dead band on |F| [E]
        force_limit: float = 40.0,  # [N] |F| used at most [E]
        max_speed: float = 0.25,  # [m/s] virtual handle speed cap [E]
        free_joints: Sequence[int] | None = None,  # 0-based; default J1-J4 (or all)
        max_lead: float = 0.15,  # [rad] leash to the measured arm [E]
        default_acceleration: float = math.radians(180.0),  # [rad/s²] if the ROM has none
        frame: str = "handle",
        lam: float = 0.01,  # [m] damped-least-squares damping
    ) -> None:
        if limits.n != robot.n:
            raise InvalidGain(f"limits have {limits.n} joints, robot {robot.n}")
        self.robot, self.limits, self.n, self.frame = robot, limits, robot.n, frame
        self.mass = _check("mass", mass, 1e-3)
        self.damping = _check("damping", damping, 0.0)
        self.deadband = _check("deadband", deadband, 0.0)
        self.force_limit = _check("force_limit", force_limit, 0.0)
        self.max_speed = _check("max_speed", max_speed, 0.0)
        self.max_lead = _check("max_lead", max_lead, 0.0)
        self.lam2 = _check("lam", lam, 0.0) ** 2
        if free_joints is None:
            free_joints = range(4) if robot.n == 7 else range(robot.n)
        self.free = np.array(sorted(set(free_joints)), dtype=int)
        if self.free.size == 0 or self.free.min() < 0 or self.free.max() >= robot.n:
            raise InvalidGain(f"free_joints must be 0-based indices in 0..{robot.n - 1}")
        acc = np.where(np.isfinite(limits.acceleration), limits.acceleration, default_acceleration)
        self.a_max: Vec = acc
        self.a_brake: Vec = 0.5 * acc
        self._two_ab: Vec = 2.0 * self.a_brake
        self.lower: Vec = limits.lower.copy()  # ROM in force [rad] (narrowed by tighten)
        self.upper: Vec = limits.upper.copy()
        self.wall_lower: Vec = limits.lower.copy()  # the walls of steps 2 and 5 [rad]
        self.wall_upper: Vec = limits.upper.copy()
        self._beyond = False  # whether a wall stands beyond its bound
        self.q: Vec = np.zeros(self.n)  # reference pose [rad]
        self.qd: Vec = np.zeros(self.n)  # reference velocity [rad/s]
        self.qdd: Vec = np.zeros(self.n)  # reference acceleration [rad/s²]
        self.v: Vec = np.zeros(3)  # virtual handle velocity [m/s]
        self.force_used: Vec = np.zeros(3)  # [N] after dead band and saturation
        self.hold_still = False  # a rest: the patient's push moves nothing
        self._w: Vec = np.zeros(self.n)  # scratch: the new joint velocity
        self._w0: Vec = np.zeros(self.n)  # scratch: the same before the limits
        self._stop: Vec = np.zeros(self.n)  # scratch: where the reference can stop [rad]
        self._eye = np.eye(3)

    def reset(self, state: JointState) -> None:
        """Start at the measured pose (clipped into ``limits``), at rest. A ROM narrowed
        by :meth:`tighten` stays narrowed; if the start pose is beyond it, the walls
        stand at the pose (no step), and close as the patient moves back in."""
        q = np.where(np.isfinite(state.q), state.q, 0.5 * (self.limits.lower + self.limits.upper))
        np.clip(q, self.limits.lower, self.limits.upper, out=self.q)
        self.qd[:] = 0.0
        self.qdd[:] = 0.0
        self.v[:] = 0.0
        self.force_used[:] = 0.0
        np.maximum(self.upper, self.q, out=self.wall_upper)
        np.minimum(self.lower, self.q, out=self.wall_lower)
        self._close_walls()

    def tighten(self, lower: Vec, upper: Vec) -> None:
        """Narrow the ROM in force at once, as ``app.safety.Safety.tighten`` does:
        ``lower``, ``upper`` (n,) [rad], finite; per joint ``lower ← max(old, new)``,
        ``upper ← min(old, new)`` (never a widening; wrong shapes or non-finite values
        raise :class:`~control.base.InvalidGain`). From the next update the walls are
        the narrowed bounds; where the reference is already beyond one, or too close to
        stop before it, its wall is where the reference comes to rest (see the class
        docstring: no step, no overspeed; it then moves only back in). O(n), once per
        request; ``limits`` (what the mode was built with) is not changed."""
        lo, hi = _narrowed(self.n, lower, upper, self.lower, self.upper)
        self.lower[:] = lo
        self.upper[:] = hi
        self._close_walls()

    def _close_walls(self) -> None:
        """Walls ← the bounds, or where the reference stops braking at ``a_b`` if that is
        beyond them, never further out than they were (in place, O(n))."""
        stop, wall = self._stop, self.wall_upper
        np.maximum(self.qd, 0.0, out=stop)
        stop *= stop
        stop /= self._two_ab
        stop += self.q
        np.minimum(wall, stop, out=wall)
        np.maximum(wall, self.upper, out=wall)
        wall = self.wall_lower
        np.minimum(self.qd, 0.0, out=stop)
        stop *= stop
        stop /= self._two_ab
        np.subtract(self.q, stop, out=stop)
        np.maximum(wall, stop, out=wall)
        np.minimum(wall, self.lower, out=wall)
        self._beyond = bool((self.wall_upper > self.upper).any()) or bool(
            (self.wall_lower < self.lower).any()
        )

    def _shape_force(self, f: Vec) -> Vec:
        mag = float(np.linalg.norm(f))
        out = self.force_used
        if mag <= self.deadband:
            out[:] = 0.0
        else:
            out[:] = f * (min(mag - self.deadband, self.force_limit) / mag)
        return out

    def update(self, t: float, dt: float, state: JointState) -> RefSample:
        if not dt > 0.0:
            return RefSample(self.q.copy(), self.qd.copy(), self.qdd.copy())
        lim = self.limits
        if self.hold_still:
            self.force_used[:] = 0.0
            f = self.force_used
        else:
            f = self._shape_force(_force(state))
        # virtual mass-damper, semi-implicit Euler
        self.v += (dt / self.mass) * f
        self.v /= 1.0 + dt * self.damping / self.mass
        sp = float(np.linalg.norm(self.v))
        if sp > self.max_speed:
            self.v *= self.max_speed / sp
        # damped least squares onto the free joints, at the reference pose
        jf = self.robot.jacobian(self.q, self.frame)[:, self.free]  # (3, k)
        w = self._w
        w[:] = 0.0
        w[self.free] = jf.T @ np.linalg.solve(jf @ jf.T + self.lam2 * self._eye, self.v)
        w_free = self._w0
        w_free[:] = w
        # 1-2. braking toward the walls and the leash to the measured arm
        hi, lo = self.wall_upper, self.wall_lower
        meas = state.q
        if np.all(np.isfinite(meas)):
            hi = np.minimum(hi, meas + self.max_lead)
            lo = np.maximum(lo, meas - self.max_lead)
        up = np.sqrt(2.0 * self.a_brake * np.maximum(hi - self.q, 0.0))
        down = np.sqrt(2.0 * self.a_brake * np.maximum(self.q - lo, 0.0))
        np.clip(w, -down, up, out=w)
        # 3. velocity limit (uniform scaling keeps the direction)
        ratio = float(np.max(np.abs(w) / lim.velocity))
        if ratio > 1.0:
            w /= ratio
        # 4. acceleration limit on the change
        dv = w - self.qd
        ratio = float(np.max(np.abs(dv) / (self.a_max * dt)))
        if ratio > 1.0:
            dv /= ratio
        w[:] = self.qd + dv
        # 5. integrate and keep inside the walls
        q_new = self.q + dt * w
        hit = (q_new < self.wall_lower) | (q_new > self.wall_upper)
        if hit.any():
            np.clip(q_new, self.wall_lower, self.wall_upper, out=q_new)
            w[hit] = (q_new[hit] - self.q[hit]) / dt
        self.qdd[:] = (w - self.qd) / dt
        self.qd[:] = w
        self.q[:] = q_new
        if self._beyond:  # a wall beyond its bound closes behind the reference
            self._close_walls()
        # anti-windup: when a limit changed the motion, keep only what the reference did
        if not np.array_equal(w, w_free):
            self.v[:] = jf @ w[self.free]
        return RefSample(self.q.copy(), self.qd.copy(), self.qdd.copy())


# ---------------------------------------------------------------------- assistive


class AssistiveMode(ReferenceGenerator):
    """Progress along an exercise driven by the patient's effort, assisted as needed.

    The exercise ``θd(·)`` is played at a *progress* ``s`` [s of trajectory time]
    instead of the clock. The patient's effort is the handle force projected on the
    path's direction, ``f_t = F · t̂``, with ``t̂`` the unit chord from the handle at
    ``θd(s)`` to the handle at ``θd(s + lookahead)`` (a chord, not the velocity: it is
    defined where the exercise is momentarily at rest, e.g. at ``s = 0`` and at the
    turning points). Progress law, with assistance ``a ∈ [0, 1]``::

        r_p = clip((f_t − f_db) / f_nom, 0, r_max)     # the patient's own rate
        r   = r_p + a (1 − r_p)                          # robot adds a × what's missing
        s̈  = clip((r − ṡ) / τ_s, ±s̈_max),  ṡ ← ṡ + dt s̈,  s ← s + dt ṡ

    so ``a = 1`` follows the nominal timing (``ṡ ≡ 1``) whatever the patient does,
    ``a = 0`` moves only with effort (none below the dead band ``f_db``), and in
    between the robot supplies the fraction ``a`` of the missing rate. ``f_nom`` [N] is
    the tangential force that earns the nominal pace; ``r_max ≤ 1`` by default, so the
    reference is never faster than the validated exercise. Progress never goes back
    (pushing against the path holds it). The reference is::

        θd(s),   θ̇d = θd'(s) ṡ,   θ̈d = θd''(s) ṡ² + θd'(s) s̈

    Start it with the arm at the exercise's start (play the approach segment of
    ``control.references.approach`` passively first): ``θd(0)`` is where it begins.

    Degenerate paths: a joint motion that does not move the handle (pronation about
    the forearm axis, with the handle on it) has no tangent (chord < 0.1 mm), so the
    3-axis force sensor sees no effort there and only the assistance advances it.

    ``clocked``: intervals ``[a, b)`` of trajectory time [s] played at the nominal pace
    whatever the effort (``ṡ = min(1, r_max)`` at once: the reference is at rest at such
    an interval's start, so no step): the approach to an exercise's start and the rests
    between repetitions, which the robot does as in passive mode (an
    approach driven by effort would stall where it turns into the exercise: its chord
    points back while the patient pushes on). Sorted, not overlapping; O(1) per update
    (progress never goes back, so one pointer walks them).

    :attr:`halted` (a pause): ``ṡ`` brakes from the rate it had, ``ṡ0``, to rest along
    a smoothstep (:class:`control.references.RateRamp`) over ``max(PAUSE_RAMP_S,
    1.875 ṡ0 / s̈_max)`` (its peak ``|s̈|`` is ``1.875 ṡ0 /`` that, within ``s̈_max``),
    whatever the effort, and stays at rest; cleared, the rate comes back through the
    progress filter (``τ_s``, ``s̈_max``) until it reaches the target, clocked interval
    or not (one resumed in its middle is not at rest: no step there either).
    """

    def __init__(
        self,
        trajectory: Trajectory,
        robot: Robot,
        assistance: float = 0.5,
        nominal_force: float = 10.0,  # [N] tangential force for the nominal pace [E]
        deadband: float = 1.0,  # [N] [E]
        lookahead: float = 0.5,  # [s] of trajectory time, for the path direction
        tau_s: float = 0.25,  # [s] progress-rate filter time constant [E]
        max_rate: float = 1.0,  # ṡ ceiling (1 = nominal speed)
        max_rate_change: float = 2.0,  # s̈ ceiling [1/s] [E]
        frame: str = "handle",
        clocked: Sequence[tuple[float, float]] = (),
    ) -> None:
        if trajectory.n != robot.n:
            raise InvalidGain(f"trajectory has {trajectory.n} joints, robot {robot.n}")
        self.trajectory, self.robot, self.n, self.frame = trajectory, robot, robot.n, frame
        self.assistance = assistance
        self.nominal_force = _check("nominal_force", nominal_force, 1e-6)
        self.deadband = _check("deadband", deadband, 0.0)
        self.lookahead = _check("lookahead", lookahead, 1e-6)
        self.tau_s = _check("tau_s", tau_s, 1e-6)
        self.max_rate = _check("max_rate", max_rate, 0.0, 4.0)
        self.max_rate_change = _check("max_rate_change", max_rate_change, 1e-6)
        self.clocked = sorted((float(a), float(b)) for a, b in clocked if b > a)
        self._next_clocked = 0
        self.s = 0.0  # progress [s of trajectory time]
        self.sd = 0.0  # ṡ
        self.sdd = 0.0  # s̈ [1/s]
        self.effort = 0.0  # [N] last tangential force f_t
        self.tangent: Vec = np.zeros(3)  # last unit path direction (0 if undefined)
        self._brake: RateRamp | None = None  # halted: ṡ's way to rest
        self._braked_for = 0.0  # [s] into it
        self._easing = False  # back from a halt: the rate filtered up to the target

    @property
    def assistance(self) -> float:
        return self._a

    @assistance.setter
    def assistance(self, value: float) -> None:
        self._a = _check("assistance", value, 0.0, 1.0)

    @property
    def halted(self) -> bool:
        return self._brake is not None

    @halted.setter
    def halted(self, value: bool) -> None:
        if value and self._brake is None:
            took = max(PAUSE_RAMP_S, 1.875 * self.sd / self.max_rate_change)
            self._brake, self._braked_for = RateRamp(0.0, self.s, self.sd, 0.0, took), 0.0
        elif not value and self._brake is not None:
            self._brake, self._easing = None, True

    def reset(self, state: JointState) -> None:
        """Start at the exercise's beginning, moving at the no-effort rate ``a``."""
        self._brake, self._easing = None, False
        self.s = 0.0
        self._next_clocked = 0
        self.sd = min(self._a, self.max_rate)
        if self._is_clocked(0.0):
            self.sd = min(1.0, self.max_rate)
        self.sdd = 0.0
        self.effort = 0.0

    def _is_clocked(self, s: float) -> bool:
        """Whether progress ``s`` is in a clocked interval (walks the pointer on)."""
        ivs = self.clocked
        while self._next_clocked < len(ivs) and ivs[self._next_clocked][1] <= s:
            self._next_clocked += 1
        return self._next_clocked < len(ivs) and ivs[self._next_clocked][0] <= s

    @property
    def progress(self) -> float:
        """``s / duration`` in [0, 1]."""
        return self.s / self.trajectory.duration

    @property
    def done(self) -> bool:
        return self.s >= self.trajectory.duration

    def update(self, t: float, dt: float, state: JointState) -> RefSample:
        traj = self.trajectory
        T = traj.duration
        if not dt > 0.0:
            q, dq, ddq = traj.evaluate(self.s)
            return RefSample(q, dq * self.sd, ddq * (self.sd * self.sd) + dq * self.sdd)
        if self._brake is not None:
            return self._braking(dt)
        q_here = traj.evaluate(self.s)[0]
        q_ahead = traj.evaluate(min(self.s + self.lookahead, T))[0]
        chord = self.robot.fk(q_ahead, self.frame) - self.robot.fk(q_here, self.frame)
        length = float(np.linalg.norm(chord))
        if length > 1e-4:
            self.tangent[:] = chord / length
            self.effort = float(_force(state) @ self.tangent)
        else:
            self.tangent[:] = 0.0
            self.effort = 0.0
        r_p = min(max((self.effort - self.deadband) / self.nominal_force, 0.0), self.max_rate)
        rate = min(r_p + self._a * (1.0 - r_p), self.max_rate)
        if self._is_clocked(self.s):
            # on the clock at once: the reference is at rest where a clocked interval
            # begins (a hold, or the rest-to-rest approach), so θ̇d = θd' ṡ steps nowhere
            rate = min(1.0, self.max_rate)
            if not self._easing:
                self.sd = rate
        if self.s >= T:
            rate = 0.0
        sdd = (rate - self.sd) / self.tau_s
        sdd = min(max(sdd, -self.max_rate_change), self.max_rate_change)
        sd = self.sd + dt * sdd
        if (rate - self.sd) * (rate - sd) < 0.0:  # do not overshoot the target rate
            sd = rate
            sdd = (sd - self.sd) / dt
        if self._easing and sd >= rate:
            self._easing = False
        s = self.s + dt * sd
        if s >= T:
            s, sd, sdd = T, 0.0, 0.0
        self.s, self.sd, self.sdd = s, sd, sdd
        q, dq, ddq = traj.evaluate(s)
        return RefSample(q, dq * sd, ddq * (sd * sd) + dq * sdd)

    def _braking(self, dt: float) -> RefSample:
        """Halted: the progress along its brake (``halted``), then at rest."""
        assert self._brake is not None
        self._braked_for += dt
        s, sd, sdd, _ = self._brake.at(self._braked_for)
        T = self.trajectory.duration
        if s >= T:
            s, sd, sdd = T, 0.0, 0.0
        self.s, self.sd, self.sdd = s, sd, sdd
        q, dq, ddq = self.trajectory.evaluate(s)
        return RefSample(q, dq * sd, ddq * (sd * sd) + dq * sdd)
