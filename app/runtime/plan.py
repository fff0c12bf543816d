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
import numpy.typing as npt

from control.trajectories import (
    CubicSpline,
    Hold,
    Piecewise,
    Repeated,
    TimeScaled,
    Trajectory,
    TrajectoryError,
    make_exercise,
)
from plant import Robot

from .spec import PlanItem

__all__ = [
    "REFERENCE_SPEED_FRACTION",
    "item_cycle",
    "item_rests",
    "item_trajectory",
    "reference_speed_limit",
    "repeat_and_scale",
    "spline_of",
]

REFERENCE_SPEED_FRACTION = 0.8
"""A plan's reference may move a joint at most this fraction of its velocity limit.

The safety layer faults at the limit itself (``app.safety``: 90°/s on the ETS-MARSE,
on the mean of the last 10 measured samples), and the tracked arm does not move at
exactly its reference's speed: it overshoots it, and the controller's switching
term makes its velocity ripple around the reference in bursts. Measured on the
simulated arm with the default controller (``rbf-ftsmc-pp``) and the default patient,
every exercise of the library played at the speed that brings its reference to a
given share of the limit (``scripts/measure_overshoot.py``; figures in the README,
"Reference speed headroom"): worst measured peak over the reference peak +9.8°/s at
90 % (shoulder rotation at 81°/s: measured 90.8°/s, a velocity fault), +6.9°/s at
85 %, +6.6°/s at 80 % (diagonal reaching, J4: 72 → 78.6°/s). 80 % (72°/s) leaves
18°/s: the default patient's worst with 11°/s to spare. Not a guarantee: the ripple comes in
bursts, and a 110 kg, 1.95 m patient with MAS 3 faulted in shoulder rotation at 80 %
(72 → 91.4°/s) though not at 75 % (README, "Reference speed headroom"). Validation
refuses a plan above it (``app.server.exercises``); the runtime plays what it is given.
"""


def reference_speed_limit(robot: Robot) -> npt.NDArray[np.float64]:
    """The fastest a plan's reference may move each joint (n,) [rad/s]
    (:data:`REFERENCE_SPEED_FRACTION` of ``robot.velocity_limit``)."""
    return REFERENCE_SPEED_FRACTION * np.asarray(robot.velocity_limit, dtype=float)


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


def item_cycle(item: PlanItem, robot: Robot) -> Trajectory:
    """One repetition of a plan item at speed 1 (the exercise's own cycle)."""
    if item.definition is None:
        return make_exercise(item.exercise_id, robot)
    return spline_of(item.definition)


def item_trajectory(item: PlanItem, robot: Robot) -> Trajectory:
    """One plan item's whole reference, for ``robot`` (the device fitted to the patient):
    its repetitions at its speed, with ``rest_s`` of holding still at the cycle's start
    between them (:func:`item_rests` says when)."""
    cycle = item_cycle(item, robot)
    if item.rest_s <= 0.0 or item.repetitions == 1:
        return repeat_and_scale(cycle, item.speed, item.repetitions)
    one = repeat_and_scale(cycle, item.speed, 1)
    if not one.is_closed(1e-6, 1e-3):
        raise TrajectoryError("only a closed cycle can be repeated: use repetitions=1")
    parts: list[Trajectory] = [one]
    for _ in range(item.repetitions - 1):
        parts += [Hold(one.end, item.rest_s), one]
    return Piecewise(parts, join_tol=1e-6)


def item_rests(item: PlanItem, robot: Robot) -> list[tuple[float, float]]:
    """The rests of :func:`item_trajectory`, ``[(start, end)]`` [s] from the item's own
    start (none without ``rest_s`` or with one repetition)."""
    if item.rest_s <= 0.0 or item.repetitions == 1:
        return []
    period = item_cycle(item, robot).duration / item.speed
    return [
        (k * period + (k - 1) * item.rest_s, k * (period + item.rest_s))
        for k in range(1, item.repetitions)
    ]
