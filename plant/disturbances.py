"""Scripted disturbances for tests and studies: torque events and sensor faults.

Torque events add to τp (eq 1) and are held for one step (zero-order hold):

- ``Step(t0, tau)``: from ``t0`` on;
- ``Pulse(t0, duration, tau)``: a rectangular pulse;
- ``Push(t0, duration, tau, ramp)``: a sustained push with smooth ramps, like a
  patient leaning out of the band;
- ``Sinusoid(amplitude, hz, phase)``: a bounded periodic τp, ``|τp_i| ≤ amplitude_i``
  (the studies' "stated bounded disturbance").

Sensor faults change what ``read()`` returns, never the true state:

- ``NaNSensor(t0, duration, joints)``: NaN in ``q``/``qd`` of those joints;
- ``StaleSensor(t0, duration)``: the last sample is repeated (same ``t`` and ``seq``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "NaNSensor",
    "Pulse",
    "Push",
    "SensorFault",
    "Sinusoid",
    "StaleSensor",
    "Step",
    "TorqueEvent",
]

Vec = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Step:
    t0: float  # [s]
    tau: Sequence[float]  # (n,) [N·m]

    def torque(self, t: float) -> Vec | None:
        return np.asarray(self.tau, float) if t >= self.t0 else None


@dataclass(frozen=True)
class Pulse:
    t0: float  # [s]
    duration: float  # [s]
    tau: Sequence[float]  # (n,) [N·m]

    def torque(self, t: float) -> Vec | None:
        return np.asarray(self.tau, float) if self.t0 <= t < self.t0 + self.duration else None


@dataclass(frozen=True)
class Push:
    t0: float  # [s]
    duration: float  # [s] including both ramps
    tau: Sequence[float]  # (n,) [N·m] plateau
    ramp: float = 0.05  # [s] raised-cosine ramp up and down

    def torque(self, t: float) -> Vec | None:
        u = t - self.t0
        if not 0.0 <= u < self.duration:
            return None
        r = max(self.ramp, 1e-9)
        w = min(1.0, u / r, (self.duration - u) / r)
        return np.asarray(self.tau, float) * (0.5 - 0.5 * math.cos(math.pi * w))


@dataclass(frozen=True)
class Sinusoid:
    amplitude: Sequence[float]  # (n,) [N·m]
    hz: float  # [Hz]
    phase: Sequence[float] | None = None  # (n,) [rad]; default 0

    def torque(self, t: float) -> Vec:
        ph = np.zeros(len(self.amplitude)) if self.phase is None else np.asarray(self.phase)
        return np.asarray(self.amplitude, float) * np.sin(2.0 * math.pi * self.hz * t + ph)


TorqueEvent = Step | Pulse | Push | Sinusoid


@dataclass(frozen=True)
class NaNSensor:
    t0: float
    duration: float
    joints: Sequence[int] = (0,)  # 0-based

    def active(self, t: float) -> bool:
        return self.t0 <= t < self.t0 + self.duration


@dataclass(frozen=True)
class StaleSensor:
    t0: float
    duration: float

    def active(self, t: float) -> bool:
        return self.t0 <= t < self.t0 + self.duration


SensorFault = NaNSensor | StaleSensor
