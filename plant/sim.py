"""The simulated plant: eq 1 integrated at a fixed step, with actuators and sensors.

One ``write`` holds the torque command for one period ``dt`` and advances the
physics by ``dt`` (the runtime's clock decides whether that is paced in real time or
free-running). ``read`` returns what the sensors see.

Integration (fixed step, default dt = 1 ms):

- ``"ode3"`` Bogacki–Shampine, the seed's solver (MATLAB's fixed-step ode3: three
  stages, ``y+ = y + h (2/9 k1 + 1/3 k2 + 4/9 k3)``);
- ``"rk4"`` classical Runge–Kutta.

Inside each stage: Pinocchio ABA on the robot *plus the patient's arm* (loads on links
3, 5, 7), viscous + smooth-Coulomb friction, and the joint stops. Inputs sampled at
the control rate — the command, scripted torque events, spasticity, tremor and the
voluntary ``Jᵀ F``, the voluntary motion (``plant.human.VoluntaryMotion``, off
unless ``plant.human.motion`` is set) and a therapist's guiding hand
(``plant.human.TherapistHand``, off unless :attr:`SimulatedPlant.therapist` is set) —
are held over the step (zero-order hold), as a 1 kHz DAC does.

Joint stops are one-sided spring-dampers outside ``[lower, upper]``: per joint,
``k = ω_s² I_i`` and ``c = 2 ω_s I_i``, with ``I_i = 1/(D⁻¹)_ii`` the effective
inertia and ``ω_s = 0.7/dt`` (critically damped), which keeps the stage eigenvalues
inside ode3's stability region. The stop never pulls. That bumper alone lets a joint
arriving at full speed penetrate several degrees (its stiffness is bounded by the
explicit step), so the stop ends rigidly ``STOP_TOLERANCE_RAD`` past the limit: there
the joint is caught and its outward velocity removed (an inelastic impact). So the
state never passes a hard limit by more than ``STOP_TOLERANCE_RAD`` (tested).

A command may arrive late by ``delay_steps`` whole periods (a transport delay ahead
of the actuator: a preallocated ring buffer; the actuator sees zero torque until the
first command arrives). Actuators saturate at the URDF effort limits and may lag
(first order, ``lag_s``).
Sensors quantise q (``encoder_counts_per_rev``), differentiate and low-pass it for
q̇, and optionally add seeded Gaussian noise. Inactive (configured) plants hold the
arm with brakes: the state does not move and torque is off.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from . import _kernels as _k
from .disturbances import NaNSensor, SensorFault, StaleSensor, TorqueEvent
from .errors import InvalidParameter, LifecycleError
from .human import HumanArm, PatientProfile, TherapistHand, human_loads
from .params import EtsMarseParams
from .robot import PinocchioDynamics, Robot
from .types import JointCommand, JointState, Lifecycle

__all__ = ["STOP_TOLERANCE_RAD", "SimConfig", "SimulatedPlant"]

Vec = npt.NDArray[np.float64]

STOP_TOLERANCE_RAD = math.radians(1.0)
"""Largest penetration past a hard limit the stop model allows under saturating torque."""

INTEGRATORS = ("ode3", "rk4")

STOP_OMEGA_DT = 0.7
"""Joint-stop natural frequency × dt: critically damped, well inside ode3's region."""


@dataclass(frozen=True)
class SimConfig:
    """Simulation switches. Defaults are the realistic plant used by sessions."""

    dt: float = 1e-3  # [s]
    integrator: str = "ode3"
    friction: bool = True
    joint_stops: bool = True
    saturate: bool = True
    lag_s: float = 0.0  # [s] actuator first-order time constant; 0 = none
    delay_steps: int = 0  # whole periods between a command's write and its actuation
    quantize: bool = True
    velocity_filter_hz: float | None = 200.0  # None = raw difference
    noise_std_rad: float = 0.0
    seed: int = 0
    encoder_counts_per_rev: int = 2**18

    def __post_init__(self) -> None:
        if self.integrator not in INTEGRATORS:
            raise InvalidParameter(
                f"integrator must be one of {INTEGRATORS}, not {self.integrator!r}"
            )
        if not 1e-5 <= self.dt <= 0.02:
            raise InvalidParameter(f"dt = {self.dt!r} s is outside [1e-5, 0.02]")
        if self.lag_s < 0 or self.noise_std_rad < 0:
            raise InvalidParameter("lag_s and noise_std_rad must be >= 0")
        d = self.delay_steps
        if isinstance(d, bool) or not isinstance(d, int | np.integer) or d < 0:
            raise InvalidParameter(f"delay_steps must be a whole number of periods >= 0, not {d!r}")

    @classmethod
    def ideal(cls, **kw: object) -> SimConfig:
        """Exact physics and perfect sensors (for property tests and studies)."""
        base: dict[str, object] = dict(quantize=False, velocity_filter_hz=None)
        base.update(kw)
        return cls(**base)  # type: ignore[arg-type]


@dataclass
class _Faults:
    torque: list[TorqueEvent] = field(default_factory=list)
    sensor: list[SensorFault] = field(default_factory=list)


class SimulatedPlant:
    """A ``Plant`` backed by Pinocchio forward dynamics.

    ``robot`` is the device model (what a controller may also know); ``patient`` adds
    the human arm the controller does not know. ``disturbances`` are scripted events.
    """

    def __init__(
        self,
        robot: Robot,
        config: SimConfig | None = None,
        patient: PatientProfile | None = None,
        disturbances: Sequence[TorqueEvent | SensorFault] = (),
        q0: Vec | None = None,
    ) -> None:
        self.config = cfg = config or SimConfig()
        self.robot = robot
        self.n = robot.n
        self.dt = cfg.dt
        self.patient = patient
        params = robot.meta.get("params")
        if patient is not None and isinstance(params, EtsMarseParams):
            self.true_robot = robot.with_loads(
                human_loads(params, patient), f"{robot.name}+patient"
            )
            self.human: HumanArm | None = HumanArm(patient, robot.n, cfg.seed)
        else:
            self.true_robot = robot
            self.human = None
        self.therapist: TherapistHand | None = None  # a guiding hand (teach and replay)
        self._faults = _Faults()
        for d in disturbances:
            self.add_disturbance(d)
        self._q0 = np.zeros(self.n) if q0 is None else np.asarray(q0, float).copy()
        self._lifecycle = Lifecycle.UNCONFIGURED
        self._rng = np.random.default_rng(cfg.seed)
        dyn = self.true_robot.dynamics
        self._b = self.true_robot.viscous if cfg.friction else np.zeros(self.n)
        self._tc = self.true_robot.coulomb if cfg.friction else np.zeros(self.n)
        self._inv_v0 = 1.0 / self.true_robot.coulomb_v0
        self._lo, self._hi = robot.lower.copy(), robot.upper.copy()
        # effective joint inertia 1 / (D⁻¹)_ii (the others free) at mid-range
        d_eff = 1.0 / np.diag(np.linalg.inv(dyn.mass_matrix(0.5 * (self._lo + self._hi))))
        omega = STOP_OMEGA_DT / cfg.dt
        self._k_stop = omega * omega * d_eff
        self._c_stop = 2.0 * omega * d_eff
        self._effort = robot.effort.copy()
        self._res = 2.0 * math.pi / cfg.encoder_counts_per_rev if cfg.quantize else 0.0
        fc = cfg.velocity_filter_hz
        self._alpha = 1.0 if fc is None else cfg.dt / (cfg.dt + 1.0 / (2.0 * math.pi * fc))
        self._lag = 1.0 if cfg.lag_s <= 0 else 1.0 - math.exp(-cfg.dt / cfg.lag_s)
        # command delay: the slot read (sent delay_steps periods ago) is then overwritten
        self._delay = int(cfg.delay_steps)
        self._ring = np.zeros((max(self._delay, 1), self.n))
        self._delayed = np.zeros(self.n)
        self._slot = 0
        self._P = np.ascontiguousarray(
            np.vstack([self._b, self._tc, self._lo, self._hi, self._k_stop, self._c_stop])
        )
        self._stops = bool(cfg.joint_stops)
        self._catch_tol = STOP_TOLERANCE_RAD if cfg.joint_stops else -1.0
        # one workspace; the named rows below are views into it (no copies per step)
        self._w = np.zeros((_k.ROWS, self.n))
        w = self._w
        self._held, self._tau = w[_k.HELD], w[_k.TAU]
        self._q2, self._v2, self._q3, self._v3 = w[_k.Q2], w[_k.V2], w[_k.Q3], w[_k.V3]
        self._q4, self._v4 = w[_k.Q4], w[_k.V4]
        self._m, self._d, self._aba = _pinocchio_aba(self.true_robot)
        self.tau_applied, self.tau_disturbance = w[_k.TAUA], w[_k.EXT]
        self._q_meas, self._qd_meas = w[_k.QM], w[_k.VM]
        self._no_noise = np.zeros(self.n)
        self._step = self._ode3 if cfg.integrator == "ode3" else self._rk4
        self.reset(self._q0)

    # ---------------------------------------------------------------- lifecycle
    @property
    def lifecycle(self) -> Lifecycle:
        return self._lifecycle

    def configure(self) -> None:
        """Connect (here: nothing to connect), brakes on, state readable."""
        self._lifecycle = Lifecycle.CONFIGURED

    def activate(self) -> None:
        if self._lifecycle is Lifecycle.UNCONFIGURED:
            raise LifecycleError("activate() needs configure() first")
        self._lifecycle = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        """Torque off, brakes on: the arm stops where it is."""
        if self._lifecycle is Lifecycle.ACTIVE:
            self._lifecycle = Lifecycle.CONFIGURED
            self.qd[:] = 0.0
            self.tau_applied[:] = 0.0

    # ---------------------------------------------------------------- set-up
    def reset(self, q0: Vec | None = None, qd0: Vec | None = None, t0: float = 0.0) -> None:
        """Put the true state at ``(q0, qd0)`` and re-seed the sensors."""
        self.t = float(t0)
        # q, qd are views of the integrator workspace: updated in place every step
        self.q, self.qd = self._w[_k.Q], self._w[_k.V]
        self.q[:] = self._q0 if q0 is None else np.asarray(q0, float)
        self.qd[:] = 0.0 if qd0 is None else np.asarray(qd0, float)
        self.tau_applied[:] = 0.0
        self.tau_disturbance[:] = 0.0
        self._ring[:] = 0.0  # no command in flight
        self._slot = 0
        self._seq = -1
        self._sense(restart=True)
        self._last: JointState | None = None

    def add_disturbance(self, d: TorqueEvent | SensorFault) -> None:
        if isinstance(d, NaNSensor | StaleSensor):
            self._faults.sensor.append(d)
        else:
            self._faults.torque.append(d)

    def clear_disturbances(self) -> None:
        self._faults = _Faults()

    # ---------------------------------------------------------------- I/O
    def read(self) -> JointState:
        """The latest sensor sample (a fault may make it NaN or stale)."""
        if self._lifecycle is Lifecycle.UNCONFIGURED:
            raise LifecycleError("read() needs configure() first")
        t = self.t
        for f in self._faults.sensor:
            if f.active(t):
                if isinstance(f, StaleSensor) and self._last is not None:
                    return self._last
                if isinstance(f, NaNSensor):
                    q, qd = self._q_meas.copy(), self._qd_meas.copy()
                    q[list(f.joints)] = np.nan
                    qd[list(f.joints)] = np.nan
                    return JointState(
                        t, q, qd, self.tau_applied.copy(), self._handle_force(), self._seq
                    )
        self._last = JointState(
            t,
            self._q_meas.copy(),
            self._qd_meas.copy(),
            self.tau_applied.copy(),
            self._handle_force(),
            self._seq,
        )
        return self._last

    def write(self, cmd: JointCommand) -> None:
        """Hold ``cmd.tau`` (n,) [N·m] for one period and advance the physics by dt."""
        if self._lifecycle is not Lifecycle.ACTIVE:
            raise LifecycleError(f"write() refused: plant is {self._lifecycle.value}, not active")
        tau = cmd.tau
        if tau.shape != (self.n,):
            raise InvalidParameter(f"torque command has shape {tau.shape}, expected ({self.n},)")
        self._external_torque()
        if self._delay:
            _k.delay(self._ring, self._slot, tau, self._delayed)
            self._slot = (self._slot + 1) % self._delay
            tau = self._delayed
        _k.actuate(self._w, tau, self._effort, self.config.saturate, self._lag)
        self._step()
        self.t += self.dt
        self._sense()

    def step(self, tau: Vec) -> JointState:
        """``write(tau)`` then ``read()``."""
        self.write(JointCommand(np.asarray(tau, float)))
        return self.read()

    # ---------------------------------------------------------------- internals
    def _handle_force(self) -> Vec:
        return self.human.force.copy() if self.human is not None else np.zeros(3)

    def _external_torque(self) -> None:
        """τp this step into ``tau_disturbance``: scripted events + the patient's torque."""
        tau = self.tau_disturbance
        h = self.human
        if not self._faults.torque and h is None and self.therapist is None:
            return
        tau[:] = 0.0
        for ev in self._faults.torque:
            v = ev.torque(self.t)
            if v is not None:
                tau += v
        if h is not None:
            if h.active:
                tau += h.involuntary_torque(self.t, self.qd)
            if h.voluntary:
                r = self.true_robot
                f = h.update_force(r.fk(self.q, "handle"), self.q, self.qd)
                tau += r.jacobian(self.q, "handle").T @ f
            m = h.motion
            if m is not None:
                own = (
                    self._no_noise
                    if m.relaxed
                    else self.true_robot.gravity(self.q) - self.robot.gravity(self.q)
                )
                tau += m.torque(self.q, self.qd, own)
        hand = self.therapist
        if hand is not None:
            own = self.true_robot.gravity(self.q) - self.robot.gravity(self.q)
            tau += hand.torque(self.t, self.q, self.qd, own)

    def _ode3(self) -> None:
        """Bogacki–Shampine, fixed step: c = (0, 1/2, 3/4), b = (2/9, 1/3, 4/9)."""
        h, w, P, iv, st, aba, m, d = (
            self.dt,
            self._w,
            self._P,
            self._inv_v0,
            self._stops,
            self._aba,
            self._m,
            self._d,
        )
        q, v, tau = self.q, self.qd, self._tau
        _k.first(w, P, iv, st)
        a = aba(m, d, q, v, tau)
        _k.advance(w, a, _k.A1, _k.V, 0.5 * h, _k.Q2, _k.V2, P, iv, st)
        a = aba(m, d, self._q2, self._v2, tau)
        _k.advance(w, a, _k.A2, _k.V2, 0.75 * h, _k.Q3, _k.V3, P, iv, st)
        a = aba(m, d, self._q3, self._v3, tau)
        _k.finish_bs3(w, a, h, P, self._catch_tol)

    def _rk4(self) -> None:
        """Classical Runge–Kutta, fixed step."""
        h, w, P, iv, st, aba, m, d = (
            self.dt,
            self._w,
            self._P,
            self._inv_v0,
            self._stops,
            self._aba,
            self._m,
            self._d,
        )
        q, v, tau = self.q, self.qd, self._tau
        _k.first(w, P, iv, st)
        a = aba(m, d, q, v, tau)
        _k.advance(w, a, _k.A1, _k.V, 0.5 * h, _k.Q2, _k.V2, P, iv, st)
        a = aba(m, d, self._q2, self._v2, tau)
        _k.advance(w, a, _k.A2, _k.V2, 0.5 * h, _k.Q3, _k.V3, P, iv, st)
        a = aba(m, d, self._q3, self._v3, tau)
        _k.advance(w, a, _k.A3, _k.V3, h, _k.Q4, _k.V4, P, iv, st)
        a = aba(m, d, self._q4, self._v4, tau)
        _k.finish_rk4(w, a, h, P, self._catch_tol)

    def _sense(self, restart: bool = False) -> None:
        """Encoders (quantised, optional seeded noise) and the filtered velocity."""
        noise = self._no_noise
        if self.config.noise_std_rad > 0:
            noise = self._rng.normal(0.0, self.config.noise_std_rad, self.n)
        if restart:  # the first sample after a reset: no difference to take yet
            _k.sense(self._w, noise, self._res, 0.0, 0.0)
            self._qd_meas[:] = self.qd
        else:
            _k.sense(self._w, noise, self._res, self._alpha, 1.0 / self.dt)
        self._seq += 1

    # ---------------------------------------------------------------- energy
    def energy(self) -> float:
        """Total mechanical energy of the true (robot + patient) model [J]."""
        r = self.true_robot
        return r.kinetic_energy(self.q, self.qd) + r.potential_energy(self.q)


AbaFn = Callable[[Any, Any, Vec, Vec, Vec], Vec]


def _pinocchio_aba(robot: Robot) -> tuple[Any, Any, AbaFn]:
    """``(model, data, aba)`` to call without wrappers: Pinocchio's ABA, or the closed form."""
    dyn = robot.dynamics
    if isinstance(dyn, PinocchioDynamics):
        return dyn.model, dyn.model.createData(), pin.aba
    return None, None, lambda _m, _d, q, v, tau: dyn.aba(q, v, tau)
