"""A session plan's references, built in the control process from plain data.

The web side validates a plan against the patient (``app.server.exercises``) and sends
each item as data (:class:`app.runtime.spec.PlanItem`): a built-in exercise by its id,
a custom one by its stored definition (waypoints ``t`` [s], ``q`` (m, 7) in ``units``,
spline boundary condition ``bc``). This module turns that data into the reference the
loop plays, with nothing from the server or the database: the runtime processes import
no web code (``tests/test_layers.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from control.trajectories import (
    CubicSpline,
    Repeated,
    TimeScaled,
    Trajectory,
    TrajectoryError,
    make_exercise,
)
from plant import Robot

from .spec import PlanItem

__all__ = ["item_trajectory", "repeat_and_scale", "spline_of"]


def spline_of(definition: dict[str, Any]) -> CubicSpline:
    """A custom exercise's one repetition: the C² spline through its waypoints [rad]."""
    q = np.asarray(definition["q"], dtype=float)
    if definition["units"] == "deg":
        q = np.radians(q)
    return CubicSpline(np.asarray(definition["t"], dtype=float), q, bc=definition["bc"])


def repeat_and_scale(cycle: Trajectory, speed: float, repetitions: int) -> Trajectory:
    """``repetitions`` cycles played at ``speed`` (the caller checks the ranges).

    Raises ``TrajectoryError`` when repeating a cycle that does not close."""
    traj: Trajectory = cycle
    if repetitions != 1:
        try:
            traj = Repeated(cycle, repetitions)
        except TrajectoryError as e:
            raise TrajectoryError(
                f"{e}: this exercise cannot be repeated; use repetitions=1"
            ) from None
    if speed != 1.0:
        traj = TimeScaled(traj, speed)
    return traj


def item_trajectory(item: PlanItem, robot: Robot) -> Trajectory:
    """One plan item's whole reference, for ``robot`` (the device fitted to the patient)."""
    cycle = (
        make_exercise(item.exercise_id, robot)
        if item.definition is None
        else spline_of(item.definition)
    )
    return repeat_and_scale(cycle, item.speed, item.repetitions)
