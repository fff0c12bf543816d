from __future__ import annotations

import numpy as np
import pytest

from control.base import Diagnostics, RefSample
from plant import JointCommand, JointState, Robot, load_robot


class PDGravity:
    """A minimal Controller for loop/safety tests (independent of control/controllers)."""

    name = "test-pd"

    def __init__(self, robot: Robot) -> None:
        self.robot, self.n = robot, robot.n
        self.kp = 15.0 * robot.effort  # [N·m/rad]: full torque at ~4° of error
        self.kd = self.kp / 20.0
        self._diag = Diagnostics(robot.n)
        self.override: np.ndarray | None = None  # force an output (for fault tests)

    @property
    def diag(self) -> Diagnostics:
        return self._diag

    def reset(self, state: JointState) -> None:
        self._diag.clear()

    def update(self, t: float, dt: float, state: JointState, ref: RefSample) -> JointCommand:
        if self.override is not None:
            return JointCommand(self.override.copy())
        tau = (
            self.robot.gravity(state.q)
            + self.kp * (ref.q - state.q)
            + self.kd * (ref.qd - state.qd)
        )
        return JointCommand(tau)


class FnRef:
    """A reference source from a function ``(t, state) -> RefSample`` (tests only)."""

    done = False

    def __init__(self, fn) -> None:  # type: ignore[no-untyped-def]
        self.fn = fn

    def reset(self, state: JointState) -> None:
        pass

    def update(self, t: float, dt: float, state: JointState) -> RefSample:
        return self.fn(t, state)


@pytest.fixture(scope="session")
def ets() -> Robot:
    return load_robot("ets-marse")
