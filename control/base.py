"""The controller contract, the reference sample, the control errors and diagnostics.

What every controller of ``control/`` offers (after ros2_control's controller
interface, see ``shared/docs/architecture.md``)::

    ctrl.reset(state)                         # at (re)start: clears the adaptive state
    cmd = ctrl.update(t, dt, state, ref)      # every period → JointCommand(tau (n,))
    ctrl.diag                                 # the last update's diagnostics

A controller is a pure function of its inputs plus its own adaptive state (Ŵ). It
never raises on bad *data* (NaN/Inf samples, a band violation): it returns a finite,
safe command and flags the event in :class:`Diagnostics`, so the runtime and the
safety layer decide what to do. It raises on bad *configuration*
(:class:`InvalidGain`), early, at construction.

May import: ``numpy`` and ``plant``'s public types only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from plant import JointCommand, JointState

__all__ = [
    "ControlError",
    "Controller",
    "Diagnostics",
    "InvalidGain",
    "RefSample",
    "WeightsMismatch",
]

Vec = npt.NDArray[np.float64]


class ControlError(Exception):
    """Root of every error raised by ``control``."""


class InvalidGain(ControlError, ValueError):
    """A gain (or controller option) is unknown, of the wrong shape, or out of range.

    The message names the gain and its valid range.
    """


class WeightsMismatch(ControlError, ValueError):
    """Stored RBF weights/centres do not fit the network or robot they are loaded into."""


@dataclass(frozen=True, slots=True)
class RefSample:
    """The desired motion at one instant (the paper's θd, θ̇d, θ̈d).

    ``q`` (n,) [rad], ``qd`` (n,) [rad/s], ``qdd`` (n,) [rad/s²].
    """

    q: Vec
    qd: Vec
    qdd: Vec


class Diagnostics:
    """Per-update record a runtime can log without allocation-heavy work.

    Every array is preallocated once and overwritten in place by ``update``; read
    (and copy, if kept) after each call. Shapes ``(n,)`` unless stated.

    Attributes
    ----------
    e : tracking error ``θ − θd`` [rad] (true, unclipped).
    phi : envelope ``φ(t)`` [rad] (eq 4); reported for every law, so "time outside
        the band" is comparable across controllers.
    eps : transformed error ``ε`` (eq 8; ``= e`` for laws without the transform).
    s : sliding variable of the law (eq 10, 49 or 50; ``0`` for PD/CT).
    tau_eq, tau_rl, tau_nn : the three parts of eq 37 [N·m] (``tau_nn`` is the
        compensator's torque: ``−N̂`` for the RBF, ``C q̇ + G`` for a model).
    violation : bool, ``|e| ≥ φ`` this sample.
    violations : int64, band-violation samples counted since ``reset``.
    violation_run_s : [s] how long each joint has been continuously outside.
    input_fault : bool scalar, this sample had a non-finite ``q``/``q̇``/reference
        (the command is the held last finite one, or zero after ``nan_hold_s``).
    output_fault : bool scalar, the law produced a non-finite torque (same policy).
    stale : bool scalar, ``state.seq`` repeated the previous sample's.
    n_updates, n_input_faults, n_output_faults, n_stale : counters since ``reset``.
    """

    __slots__ = (
        "e",
        "eps",
        "input_fault",
        "n_input_faults",
        "n_output_faults",
        "n_stale",
        "n_updates",
        "output_fault",
        "phi",
        "s",
        "stale",
        "tau_eq",
        "tau_nn",
        "tau_rl",
        "violation",
        "violation_run_s",
        "violations",
    )

    def __init__(self, n: int, rows: npt.NDArray[np.float64] | None = None) -> None:
        # ``rows`` (7, n) lets a kernel write every float record through one array
        r = np.zeros((7, n)) if rows is None else rows
        self.e, self.phi, self.eps, self.s = r[0], r[1], r[2], r[3]
        self.tau_eq, self.tau_rl, self.tau_nn = r[4], r[5], r[6]
        self.violation = np.zeros(n, dtype=np.bool_)
        self.violations = np.zeros(n, dtype=np.int64)
        self.violation_run_s = np.zeros(n)
        self.clear()

    def clear(self) -> None:
        """Zero every record and counter (called by ``reset``)."""
        for a in (self.e, self.phi, self.eps, self.s, self.tau_eq, self.tau_rl, self.tau_nn):
            a[:] = 0.0
        self.violation[:] = False
        self.violations[:] = 0
        self.violation_run_s[:] = 0.0
        self.input_fault = False
        self.output_fault = False
        self.stale = False
        self.n_updates = 0
        self.n_input_faults = 0
        self.n_output_faults = 0
        self.n_stale = 0

    @property
    def any_violation(self) -> bool:
        """Whether any joint is outside its band this sample."""
        return bool(self.violation.any())


@runtime_checkable
class Controller(Protocol):
    """What the runtime drives (see the module docstring)."""

    name: str
    n: int

    @property
    def diag(self) -> Diagnostics: ...

    def reset(self, state: JointState) -> None:
        """Start (again) from ``state``: clears adaptive state, counters, held command."""
        ...

    def update(self, t: float, dt: float, state: JointState, ref: RefSample) -> JointCommand:
        """One control period: ``t`` [s] now, ``dt`` [s] the period, → ``τ`` (n,) [N·m]."""
        ...
