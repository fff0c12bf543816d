"""The control process of one session.

It owns the plant, the controller and the safety layer; the server only sends it
commands and reads what it publishes. Every period (1 kHz)::

    commands (pipe) → ControlLoop.cycle (read → safety → controller → safety → write)
                    → frame into the shared-memory ring → status every 50 ms

Session states (the server checks legality before sending a command):
``armed`` (plant configured, brakes on) → ``running`` ⇄ ``paused`` → ``completed`` |
``stopped`` | ``faulted``. ``pause`` brakes the reference to rest and ``resume`` takes
it back up, neither with a step (``SessionReference.pause``). ``stop`` holds the
reference for ``HOLD_S`` then turns torque off; ``estop`` turns torque off within the
period and latches; a safety fault holds, then turns torque off (``faulted``). ``rearm``
clears the latch and returns to ``armed``: nothing moves until ``start``. A session left
``stopped`` or ``faulted`` stays braked for ``braked_linger_s``
(``EXOREHAB_BRAKED_LINGER_S``), then its process ends; a later ``rearm`` starts a new
one where the arm is. Braked frames are recorded for ``BRAKED_RECORD_S`` after torque
off (and after each later change of state while braked, e.g. a re-arm) only: the record
covers the exercise and its stop, not the linger.

**Completion and repetitions follow the measured arm** (``control.progress``): a
repetition counts when the measured joints reached the exercise's turning points in
order, within 5°; ``progress`` is the share of the plan's movement covered (never the
share of its time). When a session ends:

- *passive*: when its reference has played the plan (the robot moved the arm);
- *assistive*: when its progress along the plan reached the end (effort and
  assistance together), or every planned repetition was counted and the movement came
  to rest (a patient easing into the last pose), or when the time allowance ran out;
- *active*: when every planned repetition was counted, or when the time allowance ran
  out.

The time allowance is ``ALLOWANCE_FACTOR`` × the plan's nominal time +
``ALLOWANCE_EXTRA_S`` (moving time: pauses do not count). A session that ends on it is
``completed`` — nothing went wrong, the patient did what they could — with the
repetitions actually counted (0 if the arm never moved), the progress actually covered,
and ``end_reason`` saying so in words ("the time for the plan ran out: 0 of 3
repetitions done"), in the status, the metrics and the journal's ``complete`` entry. It
never says "completed, 100 %" for a movement that did not happen. On the simulated
plant, ``plant.patient_capability`` (0..1) makes the simulated patient try to follow
the plan (``plant.human.ExerciseFollowing``); without it the patient stays passive.

**Rest between repetitions** (``rest_s`` per plan item): the arm holds still at the
exercise's start pose — passive and assistive, a hold in the plan's reference (played on
the clock in assistive mode); active, after each counted repetition the admittance
ignores the patient's push (``ActiveMode.hold_still``). A rest counts neither as
movement (repetitions, progress, participation) nor as tracking error (the metrics);
the status says ``resting`` and the seconds left.

**Participation** (``control.participation``): each running period the patient's and
the robot's power into the arm are added up (positive work only); ``participation`` is
the patient's share, ``effort_n`` the handle force they push with, in the status and
the metrics.

``assistance`` (an assistive session, any state) sets the assistance level ``a`` of
the progress law (``control.modes.AssistiveMode``) from the next period, and for a later
start; the status's ``assistance`` says the level in force and echoes the request's
``seq``.

``limits`` (any state) narrows the safety layer's position limits at once: a range of
motion edited while the session runs (``app.safety.Safety.tighten``), and, in the same
period, the mode's own walls (``control.modes.ActiveMode.tighten``: the admittance's
reference brakes to rest at the new limit instead of running into the safety layer's;
a planned exercise, passive or assistive, is played as validated); a later start's mode
gets the narrowed range too. The status's ``limits`` says what is checked and echoes the
request's ``seq``.

Heartbeat: the runtime supervisor (``app.runtime.supervisor``) sends ``hb`` every
100 ms. If none arrives for ``heartbeat_timeout_s``, or the pipe breaks (the
supervisor died), the process turns
torque off at once and exits: motion never outlives its supervisor.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import numpy.typing as npt

from control.assessment import GuidedMode, Phase, TransparentMode, assessment_mode
from control.base import RefSample
from control.controllers import make_controller, pretrained_rbf, uses_rbf
from control.gains import FtsmcGains, default_gains, with_overrides
from control.metrics import MetricsAccumulator
from control.modes import ActiveMode, AssistiveMode, PassiveMode
from control.participation import ParticipationAccumulator, powers
from control.performance import Envelope
from control.progress import ItemPath, RepetitionCounter
from control.references import Limits, RateRamp, approach
from control.trajectories import Piecewise, Trajectory
from plant import (
    EtsMarseParams,
    ExerciseFollowing,
    IsometricEffort,
    JointState,
    Lifecycle,
    PatientProfile,
    RelaxedPatient,
    SimConfig,
    SimulatedPlant,
    TherapistHand,
    TissueParams,
    VoluntaryMotion,
    VoluntaryParams,
    human_loads,
    load_robot,
)

from ..reasons import N_, Reason
from ..runner import ControlLoop, FastClock, RealtimeClock
from ..safety import FaultCode, Safety, SafetyConfig
from .cpu import pin
from .plan import item_cycle, item_rests, item_trajectory
from .spec import PlanItem, SessionSpec
from .telemetry import FrameRing
from .watch import Watchdog

__all__ = ["STATES", "main"]

Vec = npt.NDArray[np.float64]
STATES = ("idle", "armed", "running", "paused", "completed", "stopped", "faulted", "aborted")
CODE = {s: i for i, s in enumerate(STATES)}
HOLD_S = 0.5  # [s] reference hold before torque off, on stop and on completion
STATUS_EVERY_S = 0.05
BRAKED_RECORD_S = 1.0  # [s] braked frames recorded after torque off (the stop is visible)
TEACH_DEFAULT_S = 60.0  # [s] a teach run's length when neither it nor a demonstration says
TEACH_TAIL_S = 1.5  # [s] a simulated demonstration's run: stillness after it
TEACH_MAX_S = 600.0  # [s] the longest teach run (the longest custom exercise)
ALLOWANCE_FACTOR = 2.0  # the time a patient-led session may take: twice the plan's …
ALLOWANCE_EXTRA_S = 10.0  # … nominal time, and 10 s more [s]
THERAPY_MODES = ("passive", "active", "assistive")  # a plan, its repetitions, participation


def plan_paths(spec: SessionSpec, robot: Any) -> list[ItemPath]:
    """What the measured arm must do: each plan item's turning points (control.progress)."""
    return [ItemPath.of(item_cycle(it, robot), it.repetitions) for it in spec.plan]


class SessionReference:
    """The session's reference: approach + plan, played by the mode; pause and hold.

    Implements the runner's ``RefSource``. Times are loop times [s] on the dt grid.
    """

    patient_model: Any = None  # assessments: the device with the patient's arm estimate
    teach_duration: float | None = None  # mode "teach": the run's length [s] (Worker)

    def __init__(self, spec: SessionSpec, robot: Any, limits: Limits, dt: float) -> None:
        self.spec, self.robot, self.limits, self.dt = spec, robot, limits, dt
        self.items = [item_trajectory(it, robot) for it in spec.plan]
        self.paths = plan_paths(spec, robot)
        self.counter = RepetitionCounter(self.paths) if self.paths else None
        self.allowance = math.inf  # [s] of moving time, for the patient-led modes
        # rests between repetitions: windows of the plan's time [s] (passive: the clock;
        # assistive: the progress s); active: after each counted repetition
        self.rests: list[tuple[float, float]] = []
        self._rest_k = 0  # the first rest window not yet over (time only goes on)
        self._rest_until: float | None = None  # active: the rest under way ends [s]
        self._reps_seen = 0
        self.resting = False
        self.mode: Any = None
        self.segments: list[tuple[float, float, int, float]] = []  # start, end, item, cycle
        self.duration = 0.0
        self._hold: RefSample | None = None
        self._paused_at: float | None = None
        self._shift = 0.0
        self._last: RefSample | None = None
        self._tau = 0.0
        self._t_last = 0.0  # the loop time of the last update [s]
        self._ramp: RateRamp | None = None  # passive: a pause's or resume's rate ramp
        self._t0 = 0.0
        self._narrowed: tuple[Vec, Vec] | None = None  # live limits so far [rad]
        self.assistance = float(spec.assistance)  # the assistive level in force, in [0, 1]

    def tighten(self, lower: Vec, upper: Vec) -> None:
        """Narrow the mode's range of motion (n,) [rad] now and for every later start."""
        if self._narrowed is not None:
            lower = np.maximum(self._narrowed[0], lower)
            upper = np.minimum(self._narrowed[1], upper)
        self._narrowed = (np.array(lower, float), np.array(upper, float))
        if self.mode is not None:
            self.mode.tighten(*self._narrowed)

    def set_assistance(self, level: float) -> None:
        """The assistive mode's level from now on (and for a later start), in [0, 1]."""
        self.assistance = float(level)
        if isinstance(self.mode, AssistiveMode):
            self.mode.assistance = self.assistance

    def reset(self, state: JointState) -> None:
        """Build the plan from the measured pose: approach, items, approaches between."""
        if self.spec.mode == "assessment":
            self._reset_assessment(state)
            return
        if self.spec.mode == "teach":
            self._reset_teach(state)
            return
        parts: list[Trajectory] = []
        q = np.asarray(state.q, float)
        t = 0.0
        self.segments = []
        clocked: list[tuple[float, float]] = []  # the robot's own moves (approaches)
        self.rests, self._rest_k, self._rest_until, self._reps_seen = [], 0, None, 0
        self.resting = False
        for i, traj in enumerate(self.items):
            move = approach(traj, q).move
            parts.append(move)
            clocked.append((t, t + move.duration))
            t += move.duration
            cycle = traj.duration / max(1, self.spec.plan[i].repetitions)
            self.segments.append((t, t + traj.duration, i, cycle))
            parts.append(traj)
            rests = [(t + a, t + b) for a, b in item_rests(self.spec.plan[i], self.robot)]
            self.rests += rests
            clocked += rests  # assistive: the rest runs on the clock, effort or not
            t += traj.duration
            q = traj.end
        whole = Piecewise(parts)
        self.duration = whole.duration
        self.allowance = ALLOWANCE_FACTOR * self.duration + ALLOWANCE_EXTRA_S
        if self.counter is not None:
            self.counter.reset()
        sm = self.spec.mode
        if sm == "passive":
            self.mode = PassiveMode(whole, self.dt)
        elif sm == "active":
            self.mode = ActiveMode(self.robot, self.limits)
        else:
            self.mode = AssistiveMode(whole, self.robot, self.assistance, clocked=clocked)
        self.mode.reset(state)
        if self._narrowed is not None:
            self.mode.tighten(*self._narrowed)
        self._clock_from(state)

    def _reset_assessment(self, state: JointState) -> None:
        """Mode ``assessment``: the guided protocol (``control.assessment``), no plan."""
        spec = self.spec.assessment or {}
        kind, joints = str(spec.get("kind", "rom-active")), spec.get("joints", ())
        self.mode = assessment_mode(kind, self.robot, self.limits, joints, self.patient_model)
        self.mode.reset(state)  # a guided mode plans from the pose
        self.duration = self.mode.duration
        self.segments = [(0.0, self.duration, 0, self.duration)]
        if self._narrowed is not None:
            self.mode.tighten(*self._narrowed)
        self._clock_from(state)

    def _reset_teach(self, state: JointState) -> None:
        """Mode ``teach``: every joint transparent (``TransparentMode(all_free=True)``)
        for the run's duration (``teach_duration`` [s], set by the worker from the spec);
        the arm goes where the therapist's hands take it, and the session's telemetry
        records it. No plan."""
        self.duration = float(self.teach_duration or TEACH_DEFAULT_S)
        protocol = (Phase(0, 0, self.duration),)
        self.mode = TransparentMode(self.robot, self.limits, protocol, all_free=True)
        self.segments = [(0.0, self.duration, 0, self.duration)]
        self.mode.reset(state)
        if self._narrowed is not None:
            self.mode.tighten(*self._narrowed)
        self._clock_from(state)

    def _clock_from(self, state: JointState) -> None:
        """The reference's clock from ``state``'s time: not paused, not held, no ramp."""
        self._t0 = float(state.t)
        self._hold, self._paused_at, self._shift, self._tau = None, None, 0.0, 0.0
        self._ramp = None

    def _rest_now(self) -> bool:
        """Whether the plan is in a rest between repetitions (O(1) amortised)."""
        if self.spec.mode == "active":
            c = self.counter
            if c is not None and c.total > self._reps_seen:  # a repetition just counted
                self._reps_seen = c.total
                item = self.spec.plan[min(c.item, len(c.items) - 1)]
                if not c.finished and c.point == 0 and c.done[c.item] > 0 and item.rest_s > 0:
                    self._rest_until = self._tau + item.rest_s
            if self._rest_until is not None and self._tau >= self._rest_until:
                self._rest_until = None
            self.mode.hold_still = self._rest_until is not None or self._paused_at is not None
            return self._rest_until is not None
        x = self.mode.s if self.spec.mode == "assistive" else self._tau
        rests = self.rests
        while self._rest_k < len(rests) and rests[self._rest_k][1] <= x:
            self._rest_k += 1
        return self._rest_k < len(rests) and rests[self._rest_k][0] <= x

    def rest_left(self) -> float | None:
        """Seconds of the rest under way still to go (None when not resting)."""
        if not self.resting:
            return None
        if self._rest_until is not None:
            return max(0.0, self._rest_until - self._tau)
        x = self.mode.s if self.spec.mode == "assistive" else self._tau
        return max(0.0, self.rests[self._rest_k][1] - x)

    def update(self, t: float, dt: float, state: JointState) -> RefSample:
        if self.counter is not None and self.mode is not None:
            self.resting = self._rest_now()
            if not self.resting:  # a rest is no movement: nothing to count
                self.counter.update(state.q)  # O(n): what the measured arm reached
        self._t_last = t
        if self._hold is not None:
            return self._hold
        if self._ramp is not None:
            return self._ramped(t, dt, state)
        # paused, a mode that brakes on its own (active, assistive) still runs; its
        # moving time stands still
        self._tau = (t if self._paused_at is None else self._paused_at) - self._shift
        ref = self.mode.update(self._t0 + self._tau, dt, state)
        self._last = ref
        return ref

    def _ramped(self, t: float, dt: float, state: JointState) -> RefSample:
        """Passive, pausing or resuming: the plan played at the ramp's rate (a new
        sample each period of the ramp, ``PAUSE_RAMP_S``; none otherwise)."""
        assert self._ramp is not None
        tau, rate, rate_dot, over = self._ramp.at(t)
        self._tau = tau
        raw = self.mode.update(self._t0 + tau, dt, state)
        if not over:
            self._last = RateRamp.sample(raw, rate, rate_dot)
            return self._last
        ramp, self._ramp = self._ramp, None
        if ramp.r1 == 0.0:  # at rest on the plan's path: held there until resumed
            self._last = raw
            self.hold()
            assert self._hold is not None
            return self._hold
        # on the clock again, from the dt grid (PassiveMode's table; < dt/2 of plan time)
        self._shift = round((t - tau) / self.dt) * self.dt
        self._last = raw
        return raw

    def _rate(self) -> float:
        """The passive plan's playing rate in force (1 on the clock, 0 held)."""
        if self._ramp is not None:
            return self._ramp.at(self._t_last)[1]
        return 0.0 if self._hold is not None else 1.0

    def hold(self) -> None:
        """Freeze the reference where it is, at rest."""
        last = self._last
        if last is not None and self._hold is None:
            z = np.zeros_like(last.q)
            self._hold = RefSample(last.q.copy(), z, z.copy())

    def pause(self, t: float) -> None:
        """Come to rest without a step (``control.references.PAUSE_RAMP_S``): passive,
        the plan slows to a stop on its path (:class:`RateRamp`); assistive, the progress
        rate brakes to zero (``AssistiveMode.halted``); active, the admittance ignores
        the push and brakes (``hold_still``). Any other mode holds at once."""
        if self._paused_at is not None or self._hold is not None:
            return
        self._paused_at = t
        if self.spec.mode == "passive" and self._last is not None:
            self._ramp = RateRamp(self._t_last, self._tau, self._rate(), 0.0)
        elif isinstance(self.mode, AssistiveMode):
            self.mode.halted = True
        elif isinstance(self.mode, ActiveMode):
            self.mode.hold_still = True
        else:
            self.hold()

    def resume(self, t: float) -> None:
        """Back to the plan without a step: passive, the rate ramps up from where the
        pause left it; assistive and active, their own laws take it from rest."""
        if self._paused_at is None:
            return
        if self.spec.mode == "passive" and self._last is not None:
            self._ramp = RateRamp(self._t_last, self._tau, self._rate(), 1.0)
        else:
            self._shift += t - self._paused_at
            if isinstance(self.mode, AssistiveMode):
                self.mode.halted = False
        self._paused_at, self._hold = None, None

    @property
    def done(self) -> bool:
        """Whether the session's movement is over (the module docstring says when)."""
        sm = self.spec.mode
        if isinstance(self.mode, GuidedMode):
            # a guided assessment's phases end when their condition is met: its
            # duration is known only at the end
            return bool(self.mode.done)
        if sm == "assistive":
            counted = self.counter is not None and self.counter.finished
            rest = self.mode is not None and self.mode.sd < 0.05  # the movement came to rest
            return (
                bool(self.mode is not None and self.mode.done)
                or (counted and rest)
                or (self.timed_out)
            )
        if sm == "active" and self.counter is not None:
            return self.counter.finished or self.timed_out
        return self._tau >= self.duration

    @property
    def timed_out(self) -> bool:
        """A patient-led session's time allowance ran out (moving time, pauses excluded)."""
        return self._tau >= self.allowance

    def end_reason(self) -> str | None:
        """Why the movement ended, in words, when the plan was not done (else None)."""
        c = self.counter
        if c is None or c.finished or not self.done:
            return None
        done, planned = c.total, sum(c.planned)
        why = (
            f"the time for the plan ran out ({self.allowance:.0f} s)"
            if self.timed_out and self.spec.mode != "passive"
            else "the plan was played to its end"
        )
        return (
            f"{why}: {done} of {planned} repetitions done, {100 * c.progress:.0f} % of the movement"
        )

    def repetitions(self) -> dict[str, Any]:
        """The repetitions counted from the measured arm, per plan item and in all."""
        c = self.counter
        if c is None:
            return {"done": [], "planned": [], "total": 0, "planned_total": 0}
        return {
            "done": list(c.done),
            "planned": list(c.planned),
            "total": c.total,
            "planned_total": sum(c.planned),
        }

    def progress(self) -> tuple[float, int, int]:
        """``(share of the plan's movement covered, exercise index, repetition in
        progress)`` (0-based; the repetition is the count done in the exercise, at most
        its last), from the measured arm (``control.progress``). The status's
        ``repetitions`` has the counts."""
        c = self.counter
        if c is not None and self.spec.mode in THERAPY_MODES:
            idx = min(c.item, len(c.items) - 1)
            return c.progress, idx, min(c.done[idx], max(0, c.planned[idx] - 1))
        frac = min(1.0, self._tau / self.duration) if self.duration > 0 else 0.0
        idx, rep = 0, 0
        for start, end, i, cycle in self.segments:
            if self._tau >= start:
                idx = i
                rep = int((min(self._tau, end - 1e-9) - start) // cycle)  # cycle > 0
        return frac, idx, max(0, rep)


def simulated_patient(spec: SessionSpec, n: int) -> Any:
    """The simulated patient of an assessment (``plant.human``): moving on instruction
    (active ROM), relaxed (passive ROM) or pushing as hard as they can (strength)."""
    kind = (spec.assessment or {}).get("kind", "rom-active")
    if kind == "rom-passive":
        return RelaxedPatient(TissueParams.default(n))
    if kind == "strength":
        return IsometricEffort.default(n)
    return VoluntaryMotion(VoluntaryParams.default(n))


class Worker:
    def __init__(self, conn: Connection, spec: SessionSpec, ring: FrameRing) -> None:
        self.conn, self.spec, self.ring = conn, spec, ring
        patient = PatientProfile(**spec.patient) if spec.patient else PatientProfile()
        self.robot = robot = load_robot("ets-marse", patient)
        self.dt = 1e-3
        lo = np.radians(spec.rom_lower_deg) if spec.rom_lower_deg else None
        hi = np.radians(spec.rom_upper_deg) if spec.rom_upper_deg else None
        self.limits = Limits.for_patient(robot, lower=lo, upper=hi)
        q0 = np.asarray(spec.q0, float) if spec.q0 else np.radians([0, 20, 0, 60, 0, 0, 0])
        self.plant: Any
        self.stale_periods = 5  # the simulated plant: a repeated sample 5 times is a fault
        if spec.plant.get("kind", "sim") == "hardware":
            from plant.link import HardwarePlant, LinkClock

            self.stale_periods = round(float(spec.plant.get("stale_ms") or 10) / 1e3 / self.dt)
            self.plant = HardwarePlant(
                str(spec.plant["host"]),
                int(spec.plant["port"]),
                self.dt,
                stale_periods=self.stale_periods,
            )
            self.plant.configure()  # handshake now: a wrong address fails the arming
            link_clock = LinkClock(self.plant) if spec.clock == "realtime" else None
        else:
            self.plant = SimulatedPlant(
                robot, SimConfig(dt=self.dt), patient, q0=np.clip(q0, robot.lower, robot.upper)
            )
            link_clock = None
            if spec.mode == "assessment" and self.plant.human is not None:
                # the simulated patient follows the protocol's instructions as a patient
                # follows the therapist's (plant.human)
                self.plant.human.motion = simulated_patient(spec, robot.n)
            capability = spec.plant.get("patient_capability")
            if capability is not None and spec.mode in THERAPY_MODES and self.plant.human:
                self.plant.human.follow = self._follower(float(capability))
        self._instructed = -1  # the protocol phase last told to the simulated patient
        patient_model = None
        self._demonstration: dict[str, float] | None = None  # teach: its session times
        self._demo_path: tuple[float, float] | None = None  # teach: approach end, path end
        if spec.mode == "assessment":  # a bad protocol fails the arming, in words
            a = spec.assessment or {}
            # the patient's arm as their record estimates it (Winter's table): a guided
            # assessment tells the arm's weight from the patient's resistance or push
            params = robot.meta["params"]
            assert isinstance(params, EtsMarseParams)
            patient_model = robot.with_loads(human_loads(params, patient))
            assessment_mode(
                str(a.get("kind", "rom-active")), robot, self.limits, a.get("joints", ())
            )
        gains = default_gains(spec.controller, robot.n)
        if spec.gains:
            gains = with_overrides(gains, **spec.gains)
        rbf = None
        if uses_rbf(spec.controller) and isinstance(gains, FtsmcGains):
            rbf, _ = pretrained_rbf(robot, gains)
            if math.isinf(gains.w_max) and "w_max" not in spec.gains:
                # sessions bound the adaptive weights (projection), the studies do not
                gains = with_overrides(gains, w_max=3.0 * float(np.linalg.norm(rbf.weights)) + 1.0)
        self.gains = gains
        self.controller = make_controller(spec.controller, robot, gains=gains, rbf=rbf)
        env = Envelope(gains.phi0, gains.phif, gains.alpha)  # type: ignore[attr-defined]
        self.envelope = env
        # over the link, samples arrive on the target's clock, not ours: a period or two
        # without a fresh one is jitter; the safety layer uses the link's own limit
        stale = self.stale_periods
        self.safety = Safety(
            SafetyConfig.for_robot(
                robot,
                lower=self.limits.lower,
                upper=self.limits.upper,
                stale_periods=stale,
                max_missed_per_s=spec.max_missed_per_s,
                max_gap_s=spec.max_gap_s,
            ),
            robot,
            self.dt,
        )
        self.clock: Any = link_clock or (FastClock() if spec.clock == "fast" else RealtimeClock())
        self.ref = SessionReference(spec, robot, self.limits, self.dt)
        self.ref.patient_model = patient_model
        if spec.mode == "teach":
            self._teach_setup()
        self.loop = ControlLoop(
            self.plant,
            self.controller,
            self.ref,
            safety=self.safety,
            phi=lambda t: env.at(t)[0],
            clock=self.clock,
        )
        self.state = "armed"
        self.fault: str | None = None  # in English (the record, logs)
        self.fault_reason: Reason | None = None  # the same as a template (app.reasons)
        self.latched = False
        self.metrics = MetricsAccumulator(robot.n)
        # who did the movement's work, and the patient's effort (control.participation)
        self.participation = ParticipationAccumulator()
        self._rested = 0.0
        self.q_min = np.full(robot.n, np.inf)
        self.q_max = np.full(robot.n, -np.inf)
        self._hold_until: float | None = None
        self.estop_at: float | None = None
        self.limits_seq = 0  # the last live-limits request applied (the supervisor's number)
        self.assistance_seq = 0  # the last live assistance change applied (its number)
        self.session_t = 0.0  # [s] the session's own clock: frame times, monotonic
        self.t_base = 0.0
        self.started = False
        self.heartbeat = Watchdog(spec.heartbeat_timeout_s)  # the supervisor's 100 ms beat
        self._last_status = 0.0
        self._exit = False
        self._braked_since: float | None = None  # monotonic [s]: stopped/faulted since
        self._record_until: float | None = None  # session time [s]: braked frames until
        self._record_state = ""  # the braked state the record window was opened in
        self.idle: Any = time.sleep  # a braked tick's wait [s] (tests inject simulated time)
        self.sched = "other"
        self.cpu: int | None = None  # the CPU the loop is pinned to, if it is
        self._metrics: dict[str, Any] | None = None
        self._metrics_at = 0.0
        if self.plant.lifecycle is Lifecycle.UNCONFIGURED:
            self.plant.configure()

    def _follower(self, capability: float) -> ExerciseFollowing:
        """The simulated patient trying to do the plan (``plant.human.ExerciseFollowing``):
        its start and turning points in order, each about its exercise's start pose."""
        paths = plan_paths(self.spec, self.robot)
        poses = np.vstack([p.poses() for p in paths])
        bases = np.vstack([np.tile(p.start, (p.poses().shape[0], 1)) for p in paths])
        true = VoluntaryParams.default(self.robot.n)
        fk = self.plant.true_robot.fk
        return ExerciseFollowing(
            poses, bases, capability, true.lower, true.upper, lambda q: fk(q, "handle")
        )

    # ---------------------------------------------------------------- commands
    def handle(self, msg: dict[str, Any]) -> None:
        cmd = msg.get("cmd")
        t = self.loop.t
        if cmd == "hb":
            self.heartbeat.feed()
        elif cmd == "start" and self.state == "armed":
            self.safety.reset()
            self.metrics.reset()
            self.participation.reset()
            self._rested = 0.0  # [s] of rest so far (the metrics' clock leaves it out)
            self.loop = ControlLoop(
                self.plant,
                self.controller,
                self.ref,
                safety=self.safety,
                phi=self.loop.phi,
                clock=self.clock,
            )
            self.loop.start()
            self.t_base = self.session_t
            self.started = True
            self._set("running")
        elif cmd == "pause" and self.state == "running":
            self.ref.pause(t)
            self._set("paused")
        elif cmd == "resume" and self.state == "paused":
            self.ref.resume(t)
            self._set("running")
        elif cmd == "stop" and self.state in ("running", "paused"):
            self.ref.hold()
            self._hold_until = t + HOLD_S
            self._pending = "stopped"
        elif cmd == "stop" and self.state == "armed":
            self._set("stopped")
        elif cmd == "estop":
            self.safety.estop(t, msg.get("who", "operator"))
            self._torque_off()
            self.estop_at = self.session_t
            self.latched = True
            self._fault(N_("emergency stop pressed: torque off, latched until re-armed"))
            self._set("stopped")
        elif cmd == "protective_stop" and self.state in ("running", "paused"):
            # the runtime lost the dashboard (gone, or silent past its timeout): the
            # safety layer's protective stop — hold where the arm is, then torque off
            why = Reason.from_dict(msg.get("reason")) or str(msg.get("reason"))
            self.safety.trip(FaultCode.SUPERVISOR, why, t, hold=True)
        elif cmd == "rearm" and self.state in ("stopped", "faulted"):
            self.safety.rearm()
            self.latched = False
            self.fault = self.fault_reason = None
            self._set("armed")
        elif cmd == "limits":
            # a range of motion narrowed while the session runs: the safety layer checks
            # the narrowed limits from the next period on, whatever the state (widening
            # waits for the next session; app.safety.Safety.tighten), and the mode's own
            # walls are the same limits from the same period (control.modes)
            lo, hi = self.safety.tighten(np.radians(msg["lower_deg"]), np.radians(msg["upper_deg"]))
            self.ref.tighten(lo, hi)
            self.limits_seq = int(msg["seq"])
        elif cmd == "assistance" and self.spec.mode == "assistive":
            # the therapist's live change: the progress law's a from the next period
            # (control.modes.AssistiveMode), bounded here too
            self.ref.set_assistance(min(1.0, max(0.0, float(msg["level"]))))
            self.assistance_seq = int(msg["seq"])
        elif cmd == "shutdown":
            self._torque_off()
            self._exit = True
            close = getattr(self.plant, "close", None)
            if close is not None:
                close()
        self._send_status(force=True)

    def _torque_off(self) -> None:
        if self.plant.lifecycle is Lifecycle.ACTIVE:
            self.plant.deactivate()

    def _set(self, state: str) -> None:
        """Enter ``state`` and publish the full status at once (the server waits on it)."""
        self.state = state
        if state in ("completed", "stopped", "faulted"):
            self._metrics_at = -math.inf  # the record gets the metrics of the very end
        self.conn.send(self.status())

    # ---------------------------------------------------------------- loop
    def tick(self) -> None:
        st = self.state
        if st in ("running", "paused"):
            self._record_until = None
            self.loop.cycle()
            if self.spec.mode == "assessment":
                self._instruct()
            elif self.spec.mode == "teach":
                self._guide()
            s, t = self.loop.last_state, self.loop.t - self.dt
            assert s is not None
            ref = self.ref._last if self.ref._hold is None else self.ref._hold
            phi = self.loop.last_phi  # computed once per period, by the loop
            assert phi is not None
            self.session_t = self.t_base + t + self.dt
            if ref is not None:
                self.ring.write(
                    self.t_base + t,
                    CODE[st],
                    s.q,
                    ref.q,
                    phi,
                    self.loop.last_tau,
                    self.controller.diag.s,
                )
                resting = self.ref.resting  # neither movement nor tracking error
                follow = getattr(getattr(self.plant, "human", None), "follow", None)
                if follow is not None:
                    follow.resting = resting  # the simulated patient rests too
                if resting:
                    self._rested += self.dt
                elif np.isfinite(s.q).all():
                    # on the moving clock (rests taken out): no integral across a rest
                    self.metrics.add(t - self._rested, s.q - ref.q, self.loop.last_tau, phi)
                    np.minimum(self.q_min, s.q, out=self.q_min)
                    np.maximum(self.q_max, s.q, out=self.q_max)
                    if st == "running" and self.spec.mode in THERAPY_MODES:
                        p_patient, p_robot = powers(
                            self.robot, s.q, s.qd, self.loop.last_tau, s.handle_force
                        )
                        force = float(np.linalg.norm(s.handle_force))
                        self.participation.add(self.dt, p_patient, p_robot, force)
            if not self.safety.ok and self.safety.fault is not None and not self.latched:
                if self.safety.torque_off:
                    self.fault = self.safety.fault.message
                    self.fault_reason = self.safety.fault.reason
                    self._set("faulted")
            elif self._hold_until is not None and t >= self._hold_until:
                self._hold_until = None
                self._torque_off()
                self._set(self._pending)
            elif st == "running" and self.ref.done and self._hold_until is None:
                self.ref.hold()
                self._hold_until = t + HOLD_S
                self._pending = "completed"
        else:  # armed / stopped / faulted / completed: brakes on, keep watching
            if self.started:
                # the record shows the stop (q, zero torque) for ``BRAKED_RECORD_S``
                # after torque off, not the whole braked linger: the session's record
                # and plots cover the exercise; the session's clock runs on
                if self._record_until is None or st != self._record_state:
                    # torque off, and every later change while braked (a re-arm: the
                    # record shows that nothing moved)
                    self._record_until = self.session_t + BRAKED_RECORD_S
                    self._record_state = st
                if self.session_t < self._record_until - 1e-9:
                    s = self.plant.read()
                    nan = np.full(self.robot.n, np.nan)
                    self.ring.write(
                        self.session_t, CODE[st], s.q, nan, nan, np.zeros(self.robot.n), nan
                    )
                self.session_t += self.dt
            self.idle(self.dt)
        if self.state == "completed":
            self._exit = True
        elif self.state in ("stopped", "faulted"):
            # braked for ``braked_linger_s``, then the process ends (a
            # re-arm starts a new one where the arm was): stopped sessions must not
            # keep a real-time process each for as long as the server runs
            now = time.monotonic()
            if self._braked_since is None:
                self._braked_since = now
            elif now - self._braked_since >= self.spec.braked_linger_s:
                self._exit = True
        else:
            self._braked_since = None

    def _instruct(self) -> None:
        """Tell the simulated patient a new protocol phase, once per phase (O(1) else)."""
        mode = self.ref.mode
        human = getattr(self.plant, "human", None)
        guided = isinstance(mode, (TransparentMode, GuidedMode))
        if not guided or human is None or human.motion is None:
            return
        if mode.phase_index != self._instructed:
            self._instructed = mode.phase_index
            ph = mode.phase
            if ph is None:
                human.motion.instruct(self.plant.q.copy(), None, 0)
            else:
                human.motion.instruct(self.plant.q.copy(), ph.joint, ph.direction)

    def _teach_setup(self) -> None:
        """Mode ``teach`` on the simulated plant with a demonstration: the simulated
        therapist's hand (``plant.human.TherapistHand``) takes the arm from where it
        rests to the demonstration's start (the approach a session makes), plays it
        once, and holds its end. The path is sampled every 10 ms (the hand interpolates
        linearly). A bad demonstration fails the arming, in words."""
        teach = self.spec.teach or {}
        duration = teach.get("duration_s")
        demo = teach.get("demonstration")
        if demo and isinstance(self.plant, SimulatedPlant):
            item = PlanItem(str(demo["exercise_id"]), 1, 1.0, demo.get("definition"))
            traj = item_trajectory(item, self.robot)
            move = approach(traj, self.plant.q.copy()).move
            whole = Piecewise([move, traj])
            ts = np.linspace(0.0, whole.duration, max(2, math.ceil(whole.duration / 0.01) + 1))
            self.plant.therapist = TherapistHand(ts, whole.evaluate(ts)[0])
            self._demo_path = (float(move.duration), float(whole.duration))
            if duration is None:  # the demonstration, then TEACH_TAIL_S of stillness
                duration = whole.duration + TEACH_TAIL_S
        if duration is None:
            duration = TEACH_DEFAULT_S
        if not (isinstance(duration, int | float) and 0.0 < float(duration) <= TEACH_MAX_S):
            raise ValueError(f"teach: duration_s must be in (0, {TEACH_MAX_S:g}] s: {duration!r}")
        self.ref.teach_duration = float(duration)

    def _guide(self) -> None:
        """Teach mode: the simulated therapist's hand takes the arm in the first running
        period, stands still while the session is paused (O(1) otherwise)."""
        hand = getattr(self.plant, "therapist", None)
        if hand is None or self._demo_path is None:
            return
        t = float(self.plant.t)
        if not hand.begun:
            hand.begin(t)
            start = self.session_t
            self._demonstration = {
                "start_s": round(start + self._demo_path[0], 4),
                "end_s": round(start + self._demo_path[1], 4),
            }
        elif self.state == "paused":
            hand.pause(t)
        elif hand.paused:
            hand.resume(t)

    def teach_status(self) -> dict[str, Any] | None:
        """Mode ``teach`` only: ``{"duration_s", "demonstration": {"start_s", "end_s"} |
        None}`` — on the simulated plant, when the simulated therapist's demonstration
        starts and ends on the session's clock (as it was when the hand took the arm:
        a pause moves it later)."""
        if self.spec.mode != "teach":
            return None
        return {
            "duration_s": self.ref.teach_duration,
            "demonstration": self._demonstration,
        }

    def assessment_status(self) -> dict[str, Any] | None:
        """The assessment's instruction in force and its results so far (mode
        ``assessment`` only): ``{"kind", "phase": {joint, direction, action} | None,
        "done", "progress", "results"}``."""
        mode = self.ref.mode
        guided = isinstance(mode, (TransparentMode, GuidedMode))
        if self.spec.mode != "assessment" or not guided:
            return None
        ph = mode.phase
        phase = None
        if ph is not None:
            phase = {"joint": ph.joint, "direction": ph.direction, "action": ph.action}
        return {
            "kind": (self.spec.assessment or {}).get("kind"),
            "phase": phase,
            "done": mode.done,  # the protocol played to its end: the results are final
            "progress": round(mode.progress, 4),
            "results": mode.results(),
        }

    def status(self) -> dict[str, Any]:
        frac, idx, rep = self.ref.progress() if self.ref.segments else (0.0, 0, 0)
        s = self.loop.last_state
        now = time.monotonic()
        if self.metrics.count > 1 and now - self._metrics_at >= 0.5:
            self._metrics_at = now
            self._metrics = self.metrics.result().as_dict()
        m = self._metrics
        if m is not None:
            m["rom_min_deg"] = np.degrees(self.q_min).round(2).tolist()
            m["rom_max_deg"] = np.degrees(self.q_max).round(2).tolist()
        assessment = self.assessment_status()
        if m is not None and assessment is not None:
            m["assessment"] = assessment  # kept with the session's metrics when it ends
        teach = self.teach_status()
        if m is not None and teach is not None:
            m["teach"] = teach  # kept with the session's metrics when it ends
        reps = self.ref.repetitions()
        end_reason = self.ref.end_reason() if self.state == "completed" else None
        work = self.participation.as_dict() if self.spec.mode in THERAPY_MODES else None
        if m is not None and work is not None:
            # fresh at every status: the record is the live view's last word
            m["repetitions"] = reps
            m["progress"] = round(frac, 4)
            m["end_reason"] = end_reason
            m.update(work)  # participation, work_patient_j, work_robot_j, effort_n
        return {
            "type": "status",
            "state": self.state,
            "fault": self.fault,
            "fault_reason": None if self.fault_reason is None else self.fault_reason.as_dict(),
            "latched": self.latched,
            "progress": round(frac, 4),
            "exercise_index": idx,
            "repetition": rep,
            "repetitions_done": reps["total"],
            "repetitions": reps,
            "end_reason": end_reason,
            "resting": self.ref.resting and self.state in ("running", "paused"),
            "rest_left_s": None if (r := self.ref.rest_left()) is None else round(r, 1),
            "participation": None if work is None else work["participation"],
            "effort_n": None if work is None else work["effort_n"],
            "assistance": None
            if self.spec.mode != "assistive"
            else {"level": round(self.ref.assistance, 4), "seq": self.assistance_seq},
            "t": round(self.session_t, 4),
            "estop_at": self.estop_at,
            "pid": os.getpid(),
            "sched": self.sched,
            "cpu": self.cpu,
            "link": getattr(self.plant, "link_stats", None),
            "q": None if s is None else np.asarray(s.q).round(6).tolist(),
            "loop": self.loop.stats.health(self.dt, self.clock.now()),
            "metrics": m,
            "assessment": assessment,
            "teach": teach,
            "limits": {
                "seq": self.limits_seq,
                "lower_deg": np.degrees(self.safety.config.lower).round(3).tolist(),
                "upper_deg": np.degrees(self.safety.config.upper).round(3).tolist(),
            },
        }

    def _fault(self, msgid: str) -> None:
        """The session's fault: ``msgid`` (an English template without values)."""
        self.fault_reason = Reason(msgid)
        self.fault = self.fault_reason.english()

    def _send_status(self, force: bool = False) -> None:
        """Publish the status every ``STATUS_EVERY_S`` (or now, if ``force``).

        A periodic status is skipped when the pipe has no room: if the server is slow
        to read, the loop must not block on it (a state change is always sent).
        """
        now = time.monotonic()
        if force or now - self._last_status >= STATUS_EVERY_S:
            if not force and not self._writable():
                return
            self._last_status = now
            self.conn.send(self.status())

    def _writable(self) -> bool:
        _, w, _ = select.select([], [self.conn.fileno()], [], 0.0)
        return bool(w)

    def run(self) -> None:
        self._set("armed")
        self._send_status(force=True)
        self.heartbeat.feed()
        try:
            while not self._exit:
                while self.conn.poll():
                    self.handle(self.conn.recv())
                if self._exit:
                    # a shutdown: the plant is closed (a CI run's control process read
                    # it once more in the braked tick: "read() needs configure() first")
                    break
                if self.heartbeat.expired:
                    self._lost("the control runtime stopped answering (heartbeat lost)")
                    return
                self.tick()
                self._send_status()
        except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
            self._lost("the connection to the server broke")
            return
        self._send_status(force=True)

    def _lost(self, why: str) -> None:
        """Supervisor gone: torque off now (brakes), then leave at once.

        ``os._exit`` skips the interpreter's slow teardown: with the server gone there
        is nobody to report to, and the arm is already braked.
        """
        self.safety.trip(FaultCode.SUPERVISOR, why, self.loop.t, hold=False)
        self._torque_off()
        self.fault = why
        with contextlib.suppress(Exception):
            self._set("faulted")
        os._exit(3)


SIMULATION_NICE = 0


def batch_priority() -> None:
    """A faster-than-real-time session (``clock: "fast"``) is a simulation: work that
    waits for nothing and uses a whole CPU. It runs at the dashboard's priority (nice
    0), not the runtime's raised one (-10, inherited from it: ``supervisor.
    _outrank_the_web``), so it never starves the web server or the 3D views: measured
    here under load, the 3D view of a fast session opened with the page got no arm
    drawn within 60 s while the fast loop ran at -10. Raising a nice value needs no
    privilege."""
    with contextlib.suppress(OSError):
        if os.getpriority(os.PRIO_PROCESS, 0) < SIMULATION_NICE:
            os.setpriority(os.PRIO_PROCESS, 0, SIMULATION_NICE)


def main(conn: Connection, spec: SessionSpec, ring_name: str, n: int) -> None:
    """Entry point of the control process (``multiprocessing`` spawn target)."""
    ring = FrameRing(n, name=ring_name)
    try:
        try:
            worker = Worker(conn, spec, ring)  # set-up at normal priority
        except Exception as exc:  # report any set-up failure in words
            conn.send({"type": "error", "message": f"{type(exc).__name__}: {exc}"})
            return
        if spec.clock == "realtime":
            # SCHED_FIFO (if allowed) and no cyclic GC while the loop runs: measured
            # here, an ordinary-priority loop was paused 9-17 ms under load, longer
            # than the robot target's 10 ms watchdog (plant.link.realtime_priority)
            from plant.link import realtime_priority

            if spec.rt_cpu is not None and pin({spec.rt_cpu}):
                worker.cpu = spec.rt_cpu
            with realtime_priority() as granted:
                worker.sched = "fifo" if granted else "other"
                worker.run()
        else:
            batch_priority()
            worker.run()
    finally:
        ring.shm.close()
        with contextlib.suppress(Exception):
            conn.close()
