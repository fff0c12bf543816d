"""The exercises API's pydantic schemas (``routers.exercises``); see ``schemas`` for the rules.

Units: times [s], joint positions [rad] unless a ``units`` field says ``"deg"``,
speeds [rad/s], accelerations [rad/s²], torques [N·m]. Joint ``k`` of a list is Jk
(0-based index ``k − 1``); the device has 7 joints.

Imports nothing from the project but ``schemas``.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from fastapi import Path, Query
from pydantic import AfterValidator, BaseModel, Field, FiniteFloat, StringConstraints

from .i18n import N_
from .schemas import DECIMAL, INTEGER, StrictBody, clean_text, plain_number

__all__ = [
    "MAX_REPETITIONS",
    "MAX_SPEED",
    "MAX_WAYPOINTS",
    "BoundaryCondition",
    "Description",
    "ExerciseCreate",
    "ExerciseDetail",
    "ExerciseIdPath",
    "ExerciseName",
    "ExerciseSummary",
    "ExerciseValidation",
    "Preview",
    "RepetitionsQuery",
    "SpeedQuery",
    "Units",
    "ViolationPublic",
    "Waypoint",
]

MAX_WAYPOINTS = 2000
"""Waypoints of one custom exercise (a JSON list, or lines of a CSV file); more is a 422
naming this cap.

Measured (``python`` timing ``ExerciseCreate.model_validate_json`` +
``exercises.check_custom`` + ``exercises.definition``, 2-core development VM, best of
2): what grows with the number of waypoints is small — 500: parse 2 ms, store 3 ms;
2000: 5 ms, 5 ms; 5000: 12 ms, 13 ms (bodies of 48, 194, 484 kB) — while the check of
the spline grows with the *duration* (inverse dynamics on a 5 ms grid): 60 s ≈ 70–100
ms, 600 s ≈ 0.7–1.5 s whatever the waypoint count, and runs in a worker process
(``app.server.workers``). 2000 waypoints (3.3 Hz over the longest exercise, 600 s; 100
Hz over 20 s) keeps the per-waypoint work near 10 ms on the event loop and the JSON body
(≤ 0.4 MB even in full float precision) well inside the 1 MiB body limit, so a longer
list gets this 422, not a 413."""
MAX_SPEED = 4.0
"""The library's bound on ``speed`` (``control.trajectories.make_exercise``)."""
MAX_REPETITIONS = 100

Units = Literal["rad", "deg"]
BoundaryCondition = Literal["clamped", "natural"]
"""``clamped``: at rest at both ends (q̇ = 0); ``natural``: q̈ = 0 at both ends."""
ExerciseName = Annotated[
    str,
    StringConstraints(strip_whitespace=True, min_length=1, max_length=128),
    AfterValidator(clean_text),
]
Description = Annotated[str, Field(max_length=4000), AfterValidator(clean_text)]
ExerciseIdPath = Annotated[
    str,
    Path(
        pattern=r"^[a-z0-9][a-z0-9-]{0,63}$",
        description="a built-in's library id (e.g. `elbow-flexion`) or a custom one's "
        "(`custom-` and 12 hex digits)",
    ),
]
SpeedQuery = Annotated[
    float,
    Query(gt=0.0, le=MAX_SPEED, description="time scale: 2 plays twice as fast"),
    plain_number(DECIMAL, N_("a decimal number")),
]
RepetitionsQuery = Annotated[
    int,
    Query(ge=1, le=MAX_REPETITIONS, description="cycles in a row"),
    plain_number(INTEGER, N_("an integer")),
]


class Waypoint(StrictBody):
    t: FiniteFloat = Field(description="time [s] from the start (the first is 0)")
    q: list[FiniteFloat] = Field(
        description="the 7 joint positions J1..J7, in the exercise's units", max_length=64
    )


class ExerciseCreate(StrictBody):
    """A custom joint-space exercise: a C² cubic spline through ``waypoints``.

    At least 2 waypoints, times strictly increasing from 0, at most 600 s in all, 7
    finite positions each, in ``units`` (default radians). The spline is checked
    against the device limits (position, velocity, acceleration, and torque of the
    robot alone by inverse dynamics) before anything is stored.
    """

    name: ExerciseName
    description: Description = ""
    units: Units = "rad"
    bc: BoundaryCondition = "clamped"
    waypoints: list[Waypoint] = Field(
        max_length=MAX_WAYPOINTS, description=f"at most {MAX_WAYPOINTS} waypoints"
    )


class ExerciseSummary(BaseModel):
    """One exercise of the list: built-in (from the library) or custom (a user's)."""

    id: str = Field(description="stable: the library id of a built-in, `custom-…` otherwise")
    name: str
    description: str
    kind: Literal["builtin", "custom"]
    dof: int
    duration_s: float = Field(description="one repetition at speed 1 [s]")
    peak_speed_rad_s: list[float] = Field(description="per joint, at speed 1")
    peak_acceleration_rad_s2: list[float] = Field(description="per joint, at speed 1")
    peak_torque_nm: list[float] = Field(
        description="per joint at speed 1, predicted for the robot alone (no patient)"
    )
    repeatable: bool = Field(description="a closed cycle, so repetitions > 1 are possible")
    owner_id: int | None = Field(description="the custom exercise's owner; null for built-ins")
    created_at: datetime | None = Field(description="null for built-ins")


class Preview(BaseModel):
    """The reference sampled on a uniform grid, for a 3-D preview and a θd plot."""

    dt_s: float = Field(description="sampling step [s]: 1/50 s, coarser for long exercises")
    t: list[float] = Field(description="times [s], from 0 to the duration")
    q: list[list[float]] = Field(description="joint positions [rad], one row of 7 per time")


class ExerciseDetail(ExerciseSummary):
    bc: BoundaryCondition | None = Field(description="custom exercises only")
    units: Units | None = Field(description="the units the waypoints were given in")
    waypoints: list[Waypoint] | None = Field(description="custom exercises only, as given")
    preview: Preview


class ViolationPublic(BaseModel):
    joint: int = Field(description="1-based: 4 is J4, the elbow")
    limit: Literal[
        "finite", "lower position", "upper position", "velocity", "acceleration", "torque"
    ]
    t: float = Field(description="the first time the limit is broken [s]")
    value: float | None = Field(description="the reference's value there (null if not finite)")
    bound: float
    unit: str
    message: str


class ExerciseValidation(BaseModel):
    """The exercise at ``speed`` × ``repetitions`` against one patient's limits."""

    exercise_id: str
    patient_id: int
    speed: float
    repetitions: int
    duration_s: float = Field(description="all repetitions at this speed [s]")
    ok: bool
    violations: list[ViolationPublic] = Field(
        description="the first time each joint breaks each limit, in time order"
    )
    peak_speed_rad_s: list[float]
    peak_acceleration_rad_s2: list[float]
    peak_torque_nm: list[float] = Field(description="predicted with the patient's arm")
