"""The safety layer: between controller and plant, independent of both.

Every control period the runtime calls, in this order::

    state = plant.read()
    safety.check(t, state, q_ref, phi)        # may raise a latched fault
    tau = controller.update(...)              # untrusted
    tau = safety.filter(state, tau)           # clamp, or the protective stop's torque
    plant.write(JointCommand(tau))

Faults (each latches, with a reason in plain words): e-stop; NaN/Inf or stale sensor
data; position beyond the patient's range of motion (plus a margin); velocity over
the limit (filtered, below); a band violation (``|q − q_ref| ≥ φ``) lasting longer than
``band_fault_s``; a control-loop stall or too many missed periods; a non-finite
controller output.

**The velocity limit acts on a filtered estimate**: the mean of the last
``velocity_window`` fresh samples of measured velocity (10: 10 ms at 1 kHz), kept as a
running sum (O(1) per period), against ``velocity_limit``. Why, with numbers:

- one sample is not a speed. A plan that passes validation (references ≤ the device's
  90°/s; elbow-flexion at speed 2 peaks at 67.5°/s) read 88–96°/s on single samples
  over the robot link and faulted. The simulated plant's own velocity is a 200 Hz
  low-pass of a 2¹⁸-count encoder's difference: 1.4°/s per count at 1 kHz, ~1°/s std
  against the true speed, 7°/s at most (measured: elbow-flexion at speed 2,
  ``rbf-ftsmc-pp``, measured peak 68.1°/s against 67.6°/s true);
- averaging 10 samples divides white noise by √10 and a spike of ``k`` samples ``a``
  over the true speed adds only ``k·a/10``: four samples at 96°/s on a 67.5°/s
  movement make 79°/s;
- a real overspeed still faults within 10 ms: once 10 samples in a row are over the
  limit their mean is; a step from ``v0`` to ``v1 > limit`` trips after
  ``⌈10 (limit − v0) / (v1 − v0)⌉`` samples (67.5 → 100°/s: 7 ms). The requirement is
  20 ms. (N consecutive samples over the limit was the alternative; with noise around
  a real overspeed just above the limit it may never see N in a row.)

Stale samples (a repeated ``seq``) do not enter the window; it starts at rest (zeros)
at every start and re-arm.

**Live limits** (:meth:`Safety.tighten`): a patient's range of motion narrowed while
their session runs applies at once, to the position limits checked here; only the
narrowing (per joint, lower = max(old, new), upper = min(old, new)): a widened range
waits for the next session. The check is the one above, so the arm is stopped (a
protective stop: held where it is, then braked) once it passes the new limit by the
margin; if it is already outside the narrowed range, that happens in the next period,
where it is. The arm is never driven back into the range: a jerk towards a limit that
was just narrowed because the movement hurts is the worst thing the robot could do.

The **protective stop** (every fault but the e-stop) first holds the arm where the
fault found it (PD + the robot's gravity model, within the torque limits) for
``hold_s``, then turns torque off (``torque_off`` → the runtime deactivates the
plant: brakes on). The e-stop turns torque off within the same period. If the sensors
themselves are bad the hold is skipped: torque goes off at once. The latch clears
only with :meth:`rearm`, which never restarts motion: the runtime must be told to
start again.

This module imports only numpy and ``plant`` (types and the robot's gravity model):
a bug in a controller or in the web layer cannot reach around it.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from plant import JointState, Robot

from .reasons import N_, Reason

__all__ = ["Fault", "FaultCode", "Safety", "SafetyConfig", "SafetyState"]

Vec = npt.NDArray[np.float64]


class FaultCode(enum.Enum):
    ESTOP = "estop"
    SENSOR_NAN = "sensor_nan"
    SENSOR_STALE = "sensor_stale"
    POSITION_LIMIT = "position_limit"
    VELOCITY_LIMIT = "velocity_limit"
    BAND_VIOLATION = "band_violation"
    DEADLINE = "deadline"
    CONTROLLER_OUTPUT = "controller_output"
    LINK = "link"
    SUPERVISOR = "supervisor"


class SafetyState(enum.Enum):
    NORMAL = "normal"
    HOLDING = "holding"  # protective stop, phase 1: controlled hold
    TORQUE_OFF = "torque_off"  # protective stop, phase 2: torque off, latched


@dataclass(frozen=True)
class Fault:
    code: FaultCode
    message: str  # plain words, for the therapist (English: ``reason.english()``)
    t: float  # [s] when it was raised
    joint: int | None = None  # 0-based
    reason: Reason | None = None  # the message as a template and values (app.reasons)


@dataclass(frozen=True)
class SafetyConfig:
    """Limits and policies. Arrays are (n,) in SI units."""

    lower: Vec
    upper: Vec
    velocity_limit: Vec
    torque_limit: Vec
    position_margin: float = math.radians(3.0)  # [rad] beyond the ROM before a fault
    velocity_window: int = 10  # fresh samples whose mean velocity is checked (≥ 1)
    stale_periods: int = 5  # fresh samples missing in a row before a fault
    band_fault_s: float = 0.2  # [s] sustained band violation before a fault
    max_missed_per_s: int = 50  # missed control periods within any 1 s window
    max_gap_s: float = 0.02  # [s] one overrun that long leaves the arm uncontrolled
    hold_s: float = 0.3  # [s] controlled hold before torque off
    hold_kp: Vec | None = None  # [N·m/rad]; default: full torque at 0.2 rad
    hold_kd: Vec | None = None  # [N·m·s/rad]; default: kp / 20

    @classmethod
    def for_robot(
        cls,
        robot: Robot,
        lower: Vec | None = None,
        upper: Vec | None = None,
        band_fault_s: float = 0.2,
        hold_s: float = 0.3,
        stale_periods: int = 5,
        max_missed_per_s: int = 50,
        max_gap_s: float = 0.02,
    ) -> SafetyConfig:
        """Device limits, tightened to a patient's range of motion when given."""
        lo = robot.lower if lower is None else np.maximum(np.asarray(lower, float), robot.lower)
        hi = robot.upper if upper is None else np.minimum(np.asarray(upper, float), robot.upper)
        return cls(
            lo,
            hi,
            robot.velocity_limit.copy(),
            robot.effort.copy(),
            band_fault_s=band_fault_s,
            hold_s=hold_s,
            stale_periods=stale_periods,
            max_missed_per_s=max_missed_per_s,
            max_gap_s=max_gap_s,
        )


class Safety:
    """Stateful monitor + torque filter for one session (see the module docstring)."""

    def __init__(self, config: SafetyConfig, robot: Robot, dt: float) -> None:
        self.config = c = config
        self.robot = robot
        self.n = robot.n
        self.dt = dt
        self._kp = c.hold_kp if c.hold_kp is not None else c.torque_limit / 0.2
        self._kd = c.hold_kd if c.hold_kd is not None else self._kp / 20.0
        self._set_limits()
        self._zero = np.zeros(self.n)
        self._vwin = np.zeros((max(1, c.velocity_window), self.n))  # last samples [rad/s]
        self._vsum = np.zeros(self.n)
        self._vmean = np.zeros(self.n)
        self.reset()

    def _set_limits(self) -> None:
        c = self.config
        self._lo = c.lower - c.position_margin
        self._hi = c.upper + c.position_margin

    def tighten(self, lower: Vec, upper: Vec) -> tuple[Vec, Vec]:
        """Narrow the position limits at once (a range of motion edited during the
        session); never widen them. Returns the limits now checked, ``(lower, upper)``
        [rad]: per joint ``max(old, new)`` and ``min(old, new)``. A joint whose new
        range does not overlap the old one is left with ``lower > upper``: every
        position is outside it, so the check stops the arm where it is."""
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        if lower.shape != (self.n,) or upper.shape != (self.n,):
            raise ValueError(f"limits need {self.n} joints")
        if not (np.isfinite(lower).all() and np.isfinite(upper).all()):
            raise ValueError("limits must be finite")
        c = self.config
        lo, hi = np.maximum(c.lower, lower), np.minimum(c.upper, upper)
        self.config = dataclasses.replace(c, lower=lo, upper=hi)
        self._set_limits()
        return lo.copy(), hi.copy()

    # ---------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget everything but the configuration (a new session)."""
        self.state = SafetyState.NORMAL
        self.fault: Fault | None = None
        self.faults: list[Fault] = []
        self._last_seq: int | None = None
        self._stale_count = 0
        self._band_run = np.zeros(self.n)
        self._miss_log: deque[tuple[float, int]] = deque()
        self._miss_sum = 0  # periods missed in ``_miss_log``
        self._hold_q: Vec | None = None
        self._hold_until = 0.0
        self.band_violation_samples = 0
        self._clear_velocity()

    def _clear_velocity(self) -> None:
        self._vwin[:] = 0.0
        self._vsum[:] = 0.0
        self._vmean[:] = 0.0
        self._vk = 0  # samples taken into the window so far

    @property
    def ok(self) -> bool:
        return self.state is SafetyState.NORMAL

    @property
    def torque_off(self) -> bool:
        return self.state is SafetyState.TORQUE_OFF

    def trip(
        self,
        code: FaultCode,
        message: str | Reason,
        t: float,
        joint: int | None = None,
        hold: bool = True,
    ) -> None:
        """Raise a fault: start the protective stop (latched). Idempotent once latched.

        ``message``: plain English words, or a :class:`app.reasons.Reason` (the web side
        then writes it in the reader's language)."""
        if isinstance(message, Reason):
            f = Fault(code, message.english(), t, joint, message)
        else:
            f = Fault(code, message, t, joint)
        self.faults.append(f)
        if self.state is not SafetyState.NORMAL:
            return
        self.fault = f
        if hold and self._hold_q is not None:
            self.state = SafetyState.HOLDING
            self._hold_until = t + self.config.hold_s
        else:
            self.state = SafetyState.TORQUE_OFF

    def estop(self, t: float, who: str = "operator") -> None:
        """The STOP button: torque off at once (brakes hold the arm); latched.

        Unlike the other protective stops there is no powered hold: an e-stop must
        take effect within one control period, whatever the controller does.
        """
        self.trip(
            FaultCode.ESTOP,
            Reason(N_("emergency stop pressed by {who}"), {"who": who}),
            t,
            hold=False,
        )

    def rearm(self) -> None:
        """Clear the latch. Motion does not restart: the runtime waits for a start."""
        self.state = SafetyState.NORMAL
        self.fault = None
        self._stale_count = 0
        self._band_run[:] = 0.0
        self._miss_log.clear()
        self._miss_sum = 0
        self._hold_q = None
        self._clear_velocity()

    def deadline(self, missed: int, t: float) -> None:
        """Report how many control periods this cycle overran (0 = on time).

        Trips when one overrun leaves the arm uncontrolled for ``max_gap_s`` or more,
        or when more than ``max_missed_per_s`` periods are missed within 1 s.
        """
        if missed <= 0:
            return
        c = self.config
        self._miss_log.append((t, missed))
        self._miss_sum += missed
        while self._miss_log and self._miss_log[0][0] < t - 1.0:
            self._miss_sum -= self._miss_log.popleft()[1]
        recent = self._miss_sum
        if not self.ok:
            return
        if missed * self.dt >= c.max_gap_s:
            self.trip(
                FaultCode.DEADLINE,
                Reason(
                    N_("the control loop stalled for {ms} ms"),
                    {"ms": round(missed * self.dt * 1e3)},
                ),
                t,
            )
        elif recent > c.max_missed_per_s:
            self.trip(
                FaultCode.DEADLINE,
                Reason(N_("the control loop missed {n} periods within one second"), {"n": recent}),
                t,
            )

    # ---------------------------------------------------------------- checks
    def check(
        self, t: float, s: JointState, q_ref: Vec | None = None, phi: Vec | None = None
    ) -> None:
        """Check one sensor sample (and the tracking band, if given)."""
        if self._last_seq is not None and s.seq == self._last_seq:
            self._stale_count += 1
            if self._stale_count >= self.config.stale_periods:
                self.trip(
                    FaultCode.SENSOR_STALE,
                    Reason(
                        N_("no fresh sensor data for {n} control periods"), {"n": self._stale_count}
                    ),
                    t,
                    hold=False,
                )
            return
        self._last_seq, self._stale_count = s.seq, 0
        q, qd = s.q, s.qd
        if not (np.isfinite(q).all() and np.isfinite(qd).all()):
            j = int(np.flatnonzero(~(np.isfinite(q) & np.isfinite(qd)))[0])
            self.trip(
                FaultCode.SENSOR_NAN,
                Reason(N_("{joint}: its sensor reports an invalid value"), {"joint": j + 1}),
                t,
                j,
                hold=False,
            )
            return
        if self.ok:
            self._hold_q = q.copy()
        out = (q < self._lo) | (q > self._hi)
        if out.any():
            j = int(np.flatnonzero(out)[0])
            deg = math.degrees(q[j])
            rng = (math.degrees(self.config.lower[j]), math.degrees(self.config.upper[j]))
            self.trip(
                FaultCode.POSITION_LIMIT,
                Reason(
                    N_("{joint}: {deg}° is outside its range of motion of {lo}° to {hi}°"),
                    {
                        "joint": j + 1,
                        "deg": round(deg, 1),
                        "lo": round(rng[0]),
                        "hi": round(rng[1]),
                    },
                ),
                t,
                j,
            )
        v = self._velocity(qd)
        fast = np.abs(v) > self.config.velocity_limit
        if fast.any():
            j = int(np.flatnonzero(fast)[0])
            ms = self._vwin.shape[0] * self.dt * 1e3
            self.trip(
                FaultCode.VELOCITY_LIMIT,
                Reason(
                    N_(
                        "{joint}: moving at {speed}°/s (mean over {ms} ms) exceeds the limit "
                        "{limit}°/s"
                    ),
                    {
                        "joint": j + 1,
                        "speed": round(math.degrees(abs(v[j]))),
                        "ms": round(ms),
                        "limit": round(math.degrees(self.config.velocity_limit[j])),
                    },
                ),
                t,
                j,
            )
        if q_ref is not None and phi is not None:
            outside = np.abs(q - q_ref) >= phi
            if outside.any():
                self.band_violation_samples += 1
            self._band_run = np.where(outside, self._band_run + self.dt, 0.0)
            long = self._band_run > self.config.band_fault_s
            if long.any():
                j = int(np.flatnonzero(long)[0])
                self.trip(
                    FaultCode.BAND_VIOLATION,
                    Reason(
                        N_("{joint}: the tracking error stayed outside its band for {ms} ms"),
                        {"joint": j + 1, "ms": round(self._band_run[j] * 1e3)},
                    ),
                    t,
                    j,
                )

    def _velocity(self, qd: Vec) -> Vec:
        """Take one fresh sample into the window; the mean of the window (n,) [rad/s].

        The window starts at rest (zeros: a session starts braked), so the first
        samples after a start or a re-arm are not one-sample checks either; a real
        overspeed still fills it within ``velocity_window`` samples. O(1): a running
        sum, recomputed exactly once per window (no drift)."""
        w = self._vwin
        size = w.shape[0]
        i = self._vk % size
        self._vsum -= w[i]
        w[i] = qd
        self._vk += 1
        if i == size - 1:
            np.sum(w, axis=0, out=self._vsum)
        else:
            self._vsum += qd
        np.divide(self._vsum, size, out=self._vmean)
        return self._vmean

    @property
    def velocity_estimate(self) -> Vec:
        """The filtered velocity the limit is checked against (n,) [rad/s] (a copy)."""
        return self._vmean.copy()

    # ---------------------------------------------------------------- torque
    def filter(self, t: float, s: JointState, tau: Vec) -> Vec:
        """The torque allowed to reach the plant this period (n,) [N·m]."""
        lim = self.config.torque_limit
        if self.state is SafetyState.NORMAL:
            if not np.isfinite(tau).all():
                self.trip(
                    FaultCode.CONTROLLER_OUTPUT,
                    Reason(N_("the controller produced an invalid torque")),
                    t,
                )
            else:
                return np.clip(tau, -lim, lim)
        if self.state is SafetyState.HOLDING:
            if t >= self._hold_until or self._hold_q is None or not np.isfinite(s.q).all():
                self.state = SafetyState.TORQUE_OFF
            else:
                hold = self.robot.gravity(s.q) + self._kp * (self._hold_q - s.q) - self._kd * s.qd
                return np.clip(hold, -lim, lim)
        return self._zero.copy()
