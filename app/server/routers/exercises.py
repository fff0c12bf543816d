"""``/exercises``: the built-in library, custom waypoint trajectories, per-patient checks.

- ``GET ""``: the clinical library (built-ins, served from code, everyone sees them)
  first, then custom exercises: a therapist's own, or everyone's for an admin.
- ``GET /limits?patient_id=``: the device's limits per joint (position, speed,
  acceleration: what a custom exercise is checked against) and the patient's range of
  motion, for the exercise editor's plot.
- ``GET /{id}``: one exercise with a preview of its reference (``t``, ``q`` [rad]).
- ``POST ""`` (JSON waypoints) and ``POST /upload`` (a CSV file, multipart): a custom
  exercise, stored only if it passes every check against the device limits
  (``app.server.exercises``, which also defines the CSV format); otherwise 422 naming
  the joint, the limit and the time (or the waypoint, or the CSV line).
- ``DELETE /{id}``: one's own custom exercise (admins: any). Built-ins are 403; an
  exercise that a session's plan names is 409 (the session is a clinical record).
- ``POST /{id}/validate?patient_id=&speed=&repetitions=``: the exercise against the
  patient's range of motion and the torque predicted with the patient's arm: 200
  with ``ok`` and the violations either way.
- ``POST /{id}/fit?patient_id=``: a new custom exercise, the original scaled into the
  patient's range of motion (amplitude and offset per joint, slowed down if it must be
  to stay within the speed limits: ``app.server.exercises.fit_waypoints``), stored as
  any custom exercise (checked against the device), with its validation for the
  patient; 201. The original is untouched.

Someone else's custom exercise or patient is 404, exactly as if it did not exist.
Audited: ``exercise.create`` (with ``fitted_from`` for a fitted one) and ``exercise.delete``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends, File, Form, HTTPException, Query, Response, UploadFile
from pydantic import BaseModel, Field
from sqlalchemy import false, func, select
from sqlalchemy.orm import Session

from control.trajectories import TrajectoryError
from plant import IKError, load_robot

from ...runtime.plan import reference_speed_limit
from .. import audit
from .. import exercises as service
from ..i18n import tr
from ..models import Exercise, Patient, User
from ..schemas import MAX_ID, LimitQuery, OffsetQuery, Page
from ..schemas_exercises import (
    BoundaryCondition,
    Description,
    ExerciseCreate,
    ExerciseDetail,
    ExerciseIdPath,
    ExerciseName,
    ExerciseSummary,
    ExerciseValidation,
    RepetitionsQuery,
    SpeedQuery,
    Units,
)
from ..security import CurrentUser, SessionDep
from ..validation import DEVICE, JOINT_NAMES, JOINT_WORDS, device_limits

router = APIRouter(prefix="/exercises", tags=["exercises"])

NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "not found, or not yours"}}
CREATED: dict[int | str, dict[str, Any]] = {
    422: {"description": "malformed, or outside the device limits (the message says where)"}
}


def visible_exercise(
    exercise_id: ExerciseIdPath, user: CurrentUser, session: SessionDep
) -> service.Entry:
    """The exercise, if ``user`` may see it; otherwise 404, as if it did not exist."""
    entry = service.find(session, user, exercise_id)
    if entry is None:
        raise HTTPException(404, service.not_found_message(exercise_id))
    return entry


VisibleExercise = Annotated[service.Entry, Depends(visible_exercise)]


def _customs(user: User) -> Any:
    query = select(Exercise).where(Exercise.builtin == false())
    if user.role != "admin":
        query = query.where(Exercise.owner_id == user.id)
    return query


@router.get("")
def list_exercises(
    user: CurrentUser, session: SessionDep, limit: LimitQuery = 100, offset: OffsetQuery = 0
) -> Page[ExerciseSummary]:
    """Built-ins (library order), then custom exercises (oldest first)."""
    builtins = list(service.builtin_specs().values())
    query = _customs(user)
    customs = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    items = [
        service.summary(service.Entry(spec.id, spec=spec))
        for spec in builtins[offset : offset + limit]
    ]
    room = limit - len(items)
    if room > 0:
        rows = session.scalars(
            query.order_by(Exercise.id).limit(room).offset(max(offset - len(builtins), 0))
        ).all()
        items += [service.summary(service.Entry(row.slug, row=row)) for row in rows]
    return Page(items=items, total=len(builtins) + customs, limit=limit, offset=offset)


def _store(
    session: Session,
    user: User,
    raw: list[service.RawWaypoint],
    *,
    name: str,
    description: str,
    units: Units,
    bc: BoundaryCondition,
    source: Any,
    extra: dict[str, Any] | None = None,
) -> ExerciseDetail:
    where = ("waypoints",) if source == "json" else ("file",)
    spline, report = service.check_custom(raw, units, bc, where)
    row = Exercise(
        slug=service.new_slug(),
        name=name,
        kind="joint",
        builtin=False,
        description=description,
        definition=service.definition(raw, units, bc, source, spline, report),
        owner_id=user.id,
    )
    session.add(row)
    session.flush()
    audit.record(
        session,
        user,
        "exercise.create",
        f"exercise:{row.slug}",
        {
            "name": row.name,
            "source": source,
            "units": units,
            "bc": bc,
            "waypoints": len(raw),
            "duration_s": row.definition["figures"]["duration_s"],
            **(extra or {}),
        },
    )
    session.commit()
    return service.detail(service.Entry(row.slug, row=row))


@router.post("", status_code=201, responses=CREATED)
def create_exercise(body: ExerciseCreate, user: CurrentUser, session: SessionDep) -> ExerciseDetail:
    """A custom exercise from JSON waypoints ``[{"t": s, "q": [7 values]}...]``."""
    return _store(
        session,
        user,
        service.raw_waypoints(body.waypoints),
        name=body.name,
        description=body.description,
        units=body.units,
        bc=body.bc,
        source="json",
    )


@router.post(
    "/upload",
    status_code=201,
    responses={**CREATED, 413: {"description": "the file is larger than 1 MiB"}},
)
def upload_exercise(
    file: Annotated[
        UploadFile,
        File(description="CSV: a header `t,q1,q2,q3,q4,q5,q6,q7`, then one waypoint a line"),
    ],
    name: Annotated[ExerciseName, Form()],
    units: Annotated[Units, Form(description="of q1..q7: `deg` or `rad` (no default)")],
    user: CurrentUser,
    session: SessionDep,
    description: Annotated[Description, Form()] = "",
    bc: Annotated[BoundaryCondition, Form()] = "clamped",
) -> ExerciseDetail:
    """A custom exercise from a CSV file of waypoints.

    The file: UTF-8 text, comma-separated, at most 1 MiB. The first line is the header
    `t,q1,q2,q3,q4,q5,q6,q7` (case and spaces ignored); then one waypoint a line: the
    time [s] and the 7 joint positions J1..J7 in `units`. Times start at 0 and increase
    strictly (at most 600 s); blank lines and lines starting with `#` are skipped;
    numbers are plain decimals (`-1.5`, `2e-3`; no NaN or infinity). Errors name the
    line, counting every line of the file from 1. Example (degrees)::

        t,q1,q2,q3,q4,q5,q6,q7
        0,0,0,0,90,0,0,0
        3,30,40,0,60,0,0,0
        6,0,0,0,90,0,0,0
    """
    data = file.file.read(service.MAX_CSV_BYTES + 1)
    if len(data) > service.MAX_CSV_BYTES:
        raise HTTPException(413, tr("the file is larger than {n} bytes", n=service.MAX_CSV_BYTES))
    return _store(
        session,
        user,
        service.parse_csv(data),
        name=name,
        description=description,
        units=units,
        bc=bc,
        source="csv",
    )


class JointLimits(BaseModel):
    joint: int = Field(description="1-based: 4 is J4, the elbow")
    name: str = Field(description='as clinicians name it: "J4 elbow flexion/extension"')
    words: str = Field(description='in plain words: "Elbow"')
    lower_deg: float = Field(description="the device's lower position limit [deg]")
    upper_deg: float
    speed_deg_s: float = Field(description="the fastest an exercise may move it [deg/s]")
    acceleration_deg_s2: float = Field(description="an exercise's acceleration cap [deg/s²]")
    patient_lower_deg: float | None = Field(description="the patient's range, if asked")
    patient_upper_deg: float | None


class ExerciseLimits(BaseModel):
    """What a custom exercise must respect: the device's limits per joint and, with
    ``patient_id``, that patient's range of motion (the exercise editor draws them)."""

    patient_id: int | None
    joints: list[JointLimits]


@router.get("/limits", responses={404: {"description": "the patient is not found, or not yours"}})
def exercise_limits(
    user: CurrentUser,
    session: SessionDep,
    patient_id: Annotated[
        int | None, Query(ge=1, le=MAX_ID, description="also this patient's range of motion")
    ] = None,
) -> ExerciseLimits:
    """The device's position limits, speed limit and acceleration cap per joint (what
    ``POST /exercises`` checks), and the patient's range of motion if asked."""
    patient = _patient(session, user, patient_id) if patient_id is not None else None
    lim = device_limits()
    robot = load_robot(DEVICE)
    speed = np.degrees(reference_speed_limit(robot))
    accel = math.degrees(service.DEVICE_ACCELERATION)
    return ExerciseLimits(
        patient_id=patient_id,
        joints=[
            JointLimits(
                joint=j + 1,
                name=JOINT_NAMES[j],
                words=JOINT_WORDS[j],
                lower_deg=lim.lower_deg[j],
                upper_deg=lim.upper_deg[j],
                speed_deg_s=round(float(speed[j]), 3),
                acceleration_deg_s2=round(accel, 3),
                patient_lower_deg=None if patient is None else patient.rom_lower_deg[j],
                patient_upper_deg=None if patient is None else patient.rom_upper_deg[j],
            )
            for j in range(lim.n)
        ],
    )


@router.get("/{exercise_id}", responses=NOT_FOUND)
def read_exercise(entry: VisibleExercise) -> ExerciseDetail:
    return service.detail(entry)


@router.delete(
    "/{exercise_id}",
    status_code=204,
    responses={
        **NOT_FOUND,
        403: {"description": "a built-in exercise"},
        409: {"description": "a session's plan uses it"},
    },
)
def delete_exercise(entry: VisibleExercise, user: CurrentUser, session: SessionDep) -> Response:
    if entry.row is None:
        raise HTTPException(
            403,
            tr(
                "exercise {id} is built in (part of the library): it cannot be deleted",
                id=repr(entry.id),
            ),
        )
    used = service.sessions_using(session, entry.id)
    if used:
        raise HTTPException(
            409,
            tr(
                "exercise {id} is used by {n} session(s), which are kept as records",
                id=repr(entry.id),
                n=used,
            ),
        )
    audit.record(
        session,
        user,
        "exercise.delete",
        f"exercise:{entry.id}",
        {"name": entry.row.name, "owner_id": entry.row.owner_id},
    )
    session.delete(entry.row)
    session.commit()
    return Response(status_code=204)


def _patient(session: Session, user: User, patient_id: int) -> Patient:
    """The patient, if ``user`` may see it; 404 otherwise."""
    patient = session.get(Patient, patient_id)
    if patient is None or (user.role != "admin" and patient.therapist_id != user.id):
        raise HTTPException(404, tr("patient {id} not found", id=patient_id))
    return patient


@router.post(
    "/{exercise_id}/validate",
    responses={
        404: {"description": "the exercise or the patient is not found, or not yours"},
        422: {"description": "a bad speed or repetition count, or repeating an open cycle"},
    },
)
def validate_exercise(
    entry: VisibleExercise,
    patient_id: Annotated[int, Query(ge=1, le=MAX_ID, description="the patient's id")],
    user: CurrentUser,
    session: SessionDep,
    speed: SpeedQuery = 1.0,
    repetitions: RepetitionsQuery = 1,
) -> ExerciseValidation:
    """Check the exercise against the patient's range of motion and predicted torque."""
    patient = _patient(session, user, patient_id)
    try:
        return service.validate_for_patient(entry, patient, speed, repetitions)
    except (TrajectoryError, IKError) as e:
        raise HTTPException(
            422,
            tr(
                "exercise {id} cannot be played for patient {patient}: {why}",
                id=repr(entry.id),
                patient=patient_id,
                why=e,
            ),
        ) from None


class FitResult(BaseModel):
    """A fitted exercise: the new custom exercise, how each joint was fitted, and its
    validation for the patient."""

    exercise: ExerciseDetail
    time_scale: float = Field(description="how many times slower than the original (>= 1)")
    joints: list[dict[str, Any]] = Field(
        description="per joint: scale (amplitude factor), from_deg and to_deg ranges"
    )
    validation: ExerciseValidation


@router.post(
    "/{exercise_id}/fit",
    status_code=201,
    responses={
        404: {"description": "the exercise or the patient is not found, or not yours"},
        422: {"description": "the patient's range of motion leaves no room"},
    },
)
def fit_exercise(
    entry: VisibleExercise,
    patient_id: Annotated[int, Query(ge=1, le=MAX_ID, description="the patient's id")],
    user: CurrentUser,
    session: SessionDep,
) -> FitResult:
    """A custom copy of the exercise scaled into the patient's range of motion."""
    patient = _patient(session, user, patient_id)
    try:
        fitted = service.fit_for_patient(entry, patient)
    except (TrajectoryError, IKError) as e:
        raise HTTPException(
            422,
            tr(
                "exercise {id} cannot be fitted to patient {patient}: {why}",
                id=repr(entry.id),
                patient=patient_id,
                why=e,
            ),
        ) from None
    raw = [
        service.RawWaypoint(("waypoints", i), f"waypoints[{i}]", float(t), np.degrees(q).tolist())
        for i, (t, q) in enumerate(zip(fitted.t, fitted.q, strict=True))
    ]
    name = service.summary(entry).name
    detail = _store(
        session,
        user,
        raw,
        name=tr("{name} (fitted to {code})", name=name, code=patient.code)[:128],
        description=tr(
            "{name}, scaled into the range of motion of patient {code}",
            name=name,
            code=patient.code,
        ),
        units="deg",
        bc=fitted.bc,
        source="json",
        extra={"fitted_from": entry.id, "patient_id": patient.id},
    )
    new = service.find(session, user, detail.id)
    assert new is not None
    return FitResult(
        exercise=detail,
        time_scale=round(fitted.time_scale, 6),
        joints=[dataclasses.asdict(f) for f in fitted.joints],
        validation=service.validate_for_patient(new, patient),
    )
