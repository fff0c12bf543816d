"""Data that crosses the plant boundary, and the ``Plant`` lifecycle protocol.

After ros2_control's hardware interface: a plant is *unconfigured* → ``configure`` →
*configured* (state readable, torque disabled, brakes on) → ``activate`` → *active*
(torque enabled) → ``deactivate`` → *configured*. ``write`` is refused unless active.
All values are SI; shapes are written next to each field.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

__all__ = ["JointCommand", "JointState", "Lifecycle", "Plant"]

Vec = npt.NDArray[np.float64]


class Lifecycle(enum.Enum):
    UNCONFIGURED = "unconfigured"
    CONFIGURED = "configured"
    ACTIVE = "active"


@dataclass(frozen=True, slots=True)
class JointState:
    """One sensor sample.

    ``t`` [s] plant time; ``q`` (n,) [rad]; ``qd`` (n,) [rad/s] (filtered difference);
    ``tau_measured`` (n,) [N·m] actuator output; ``handle_force`` (3,) [N] from the
    handle force sensor (world frame); ``seq`` increments with every fresh sample, so
    a repeated ``seq`` means stale data.
    """

    t: float
    q: Vec
    qd: Vec
    tau_measured: Vec
    handle_force: Vec = field(default_factory=lambda: np.zeros(3))
    seq: int = 0


@dataclass(frozen=True, slots=True)
class JointCommand:
    """Joint torque command ``tau`` (n,) [N·m], held for one control period."""

    tau: Vec


@runtime_checkable
class Plant(Protocol):
    """What the runtime drives: a simulated arm, or the hardware link."""

    n: int
    dt: float

    @property
    def lifecycle(self) -> Lifecycle: ...

    def configure(self) -> None: ...
    def activate(self) -> None: ...
    def deactivate(self) -> None: ...
    def read(self) -> JointState: ...
    def write(self, cmd: JointCommand) -> None: ...
