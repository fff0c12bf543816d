"""Teach and replay: the therapist guides the arm, the runtime records it, and the
recording, trimmed and smoothed, becomes a custom exercise.

- ``POST /patients/{id}/teach`` ``{"clock", "duration_s"?, "demonstration"?}``: starts
  a *teach run*: a session of its own (a ``sessions`` row with no plan, mode
  ``passive``: the patient is moved; the runtime's mode ``teach``) in which every joint
  is transparent (``control.assessment.TransparentMode(all_free=True)``: the robot's
  own dynamics compensated, the arm goes where the hands guiding it take it) under the
  same safety layer as a therapy session, on the *patient's* range of motion, with
  STOP, the timeline and the 100 Hz telemetry of every session, on the simulated arm
  or (``plant``: ``{"kind": "hardware", "host", "port"}``, checked as a session's) the
  robot over the hardware link. It ends after ``duration_s`` (or at Stop). On the
  simulated arm, ``demonstration`` (an exercise's
  id) is played by a simulated therapist's hand (``plant.human.TherapistHand``), for
  tests and demonstrations; the run then lasts as long as that, unless told.
  The run's row carries ``loop_health["teach"]`` (what was asked) and, once it has
  moved, ``metrics["teach"]`` (the demonstration's start and end on the session clock).
- ``GET /sessions/{id}/recording``: the recorded positions ``q`` [rad] of any session
  (a teach run's above all), at most :data:`PLOT_POINTS` samples, for the trim plot.
- ``POST /sessions/{id}/recording`` ``{"name", "start_s", "end_s", "smoothing"}``: the
  recording between ``start_s`` and ``end_s`` (session time [s], as in the telemetry)
  smoothed (``smoothing``: the RMS deviation allowed, degrees) and fitted into the
  patient's range of motion and the speed and acceleration limits
  (``control.smoothing``), stored as a custom exercise (checked against the device
  like any), with its validation for the patient; 201. A window that is reversed,
  empty, shorter than :data:`MIN_WINDOW_S` or beyond the recording is a 422 saying so
  next to ``start_s``/``end_s``.

Audited: ``teach.start``; the exercise's ``exercise.create`` with ``recorded_from``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, Field, FiniteFloat

from control.smoothing import fit_into_limits, smooth
from control.trajectories import TrajectoryError
from plant import load_robot

from ...runtime.manager import Refusal, RuntimeManager
from ...runtime.telemetry import read_telemetry
from .. import audit, workers
from .. import exercises as service
from ..i18n import N_, fmt, tr
from ..models import Patient, TherapySession
from ..schemas import StrictBody
from ..schemas_exercises import (
    Description,
    ExerciseDetail,
    ExerciseIdPath,
    ExerciseName,
    ExerciseValidation,
)
from ..security import CurrentUser, SessionDep, SettingsDep
from ..validation import DEVICE, FieldError, InputInvalid
from .exercises import _store
from .patients import OwnedPatient
from .sessions import OwnedSession, PlantSpec, ResolverDep, RuntimeDep, _spec, check_plant, refusal

__all__ = ["router", "smooth_and_fit"]

router = APIRouter(tags=["teach"])

CONTROLLER = "rbf-ftsmc-pp"
MIN_WINDOW_S = 0.5
"""The shortest recording that makes an exercise [s]."""
PLOT_POINTS = 2000
"""Samples of ``GET …/recording`` at most (the plot of the trim)."""
MAX_SMOOTHING_DEG = 10.0
DEFAULT_SMOOTHING_DEG = 0.5
EDGE_S = 0.011
"""How far past the recording's first or last sample a trim may point [s] (one 100 Hz
sample and rounding): further is "beyond the recording"."""


class TeachCreate(StrictBody):
    clock: Literal["realtime", "fast"] = "realtime"
    plant: PlantSpec = Field(
        default_factory=lambda: PlantSpec(
            kind="sim", host=None, port=None, stale_ms=None, patient_capability=None
        ),
        description="the simulated arm (default), or the robot over the hardware link "
        '({"kind": "hardware", "host", "port"}, as a session\'s: the therapist\'s hands '
        "guide the real arm)",
    )
    duration_s: float | None = Field(
        None, ge=2.0, le=600.0, description="how long the run records at most [s] (default 60)"
    )
    demonstration: ExerciseIdPath | None = Field(
        None,
        description="simulated arm only: an exercise a simulated therapist's hand "
        "demonstrates (e.g. `elbow-flexion`); the run then lasts as long as it",
    )


class TeachPublic(BaseModel):
    session_id: int
    patient_id: int
    state: str
    clock: str
    duration_s: float | None
    demonstration: str | None
    estop_url: str | None


class RecordingPublic(BaseModel):
    """A session's recorded positions, for the trim plot."""

    session_id: int
    start_s: float = Field(description="the first recorded sample [s], session time")
    end_s: float = Field(description="the last one [s]")
    t: list[float]
    q: list[list[float]] = Field(description="measured positions [rad], one row of 7 per time")
    demonstration: dict[str, float] | None = Field(
        description="simulated arm: when the simulated therapist's demonstration started "
        "and ended, session time [s]"
    )


class RecordingSave(StrictBody):
    name: ExerciseName
    description: Description = ""
    start_s: FiniteFloat = Field(description="where the exercise starts, session time [s]")
    end_s: FiniteFloat = Field(description="where it ends, session time [s]")
    smoothing: float = Field(
        DEFAULT_SMOOTHING_DEG,
        ge=0.0,
        le=MAX_SMOOTHING_DEG,
        description="how far the saved path may deviate from the recording, RMS [deg]: "
        "0 keeps every detail the 0.1 s knots can carry",
    )


class RecordingResult(BaseModel):
    exercise: ExerciseDetail
    rms_deg: list[float] = Field(description="per joint: the smoothed path's RMS deviation [deg]")
    time_scale: float = Field(description="how many times slower than recorded (>= 1)")
    joints: list[dict[str, Any]] = Field(
        description="per joint: scale (amplitude factor, 1 unless the path left the range "
        "of motion), from_deg and to_deg ranges"
    )
    validation: ExerciseValidation


def _patient(db: Any, row: TherapySession) -> Patient:
    patient = db.get(Patient, row.patient_id)
    assert patient is not None  # a session's patient is kept while the session is
    return patient


@router.post(
    "/patients/{patient_id}/teach",
    status_code=201,
    responses={
        409: {"description": "the arm is in use by another session"},
        422: {"description": "an unknown demonstration"},
        503: {"description": "the control runtime could not start it"},
    },
)
def start_teach(
    body: TeachCreate,
    patient: OwnedPatient,
    user: CurrentUser,
    db: SessionDep,
    rt: RuntimeDep,
    settings: SettingsDep,
    resolver: ResolverDep,
) -> TeachPublic:
    """Start a teach run on the simulated arm or the robot (answers once it runs)."""
    check_plant(body.plant, body.clock, settings, resolver)
    if body.plant.kind == "hardware" and body.demonstration is not None:
        raise InputInvalid.one(
            "demonstration",
            tr("a demonstration is the simulated arm's: on the robot, your hands guide it"),
        )
    demo: dict[str, Any] | None = None
    if body.demonstration is not None:
        entry = service.find(db, user, body.demonstration)
        if entry is None:
            raise InputInvalid.one(
                "demonstration",
                tr("no exercise {id} to demonstrate", id=repr(body.demonstration)),
            )
        definition = dict(entry.row.definition) if entry.row is not None else None
        demo = {"exercise_id": entry.id, "definition": definition}
    row = TherapySession(
        patient_id=patient.id,
        therapist_id=patient.therapist_id,
        mode="passive",  # the patient is moved; the runtime's mode is "teach"
        exercises=[],
        controller=CONTROLLER,
        gains={},
        plant=body.plant.model_dump(exclude_none=True),
        clock=body.clock,
        state="idle",
    )
    asked = {"duration_s": body.duration_s, "demonstration": body.demonstration}
    row.loop_health = {"teach": asked}
    db.add(row)
    db.flush()
    audit.record(db, user, "teach.start", f"session:{row.id}", {"patient_id": patient.id, **asked})
    spec = dataclasses.replace(
        _spec(row, db, user, rt, resolver=resolver),
        mode="teach",
        teach={"duration_s": body.duration_s, "demonstration": demo},
    )
    db.commit()
    sid, who, uid = row.id, user.username, user.id
    try:
        rt.launch(spec, "start", "idle", who=who, user_id=uid)
    except Refusal as exc:
        raise refusal(exc, N_("the control runtime could not start it: {why}")) from None
    known = rt.get(sid)
    return TeachPublic(
        session_id=sid,
        patient_id=patient.id,
        state=known.state if known is not None else "idle",
        clock=body.clock,
        duration_s=body.duration_s,
        demonstration=body.demonstration,
        estop_url=rt.estop_url(sid),
    )


def _recorded(rt: RuntimeManager, row: TherapySession) -> tuple[np.ndarray, np.ndarray]:
    """The session's recorded ``(t (m,), q (m, 7))``: every 100 Hz sample with finite
    positions; 404 when there is none yet."""
    path = rt.telemetry_path(row.id)
    if not path.with_suffix(".json").exists():
        raise HTTPException(404, tr("session {id} has no recording yet", id=row.id))
    _cols, rows = read_telemetry(path)
    q = rows[:, 2:9]
    keep = np.isfinite(q).all(axis=1) & np.isfinite(rows[:, 0])
    t, q = rows[keep, 0], q[keep]
    if t.size:  # strictly increasing (the session clock is monotonic; be sure)
        order = np.concatenate([[True], np.diff(t) > 0])
        t, q = t[order], q[order]
    if t.size < 2:
        raise HTTPException(404, tr("session {id} has no recording yet", id=row.id))
    return t, q


def _demonstration(row: TherapySession, rt: RuntimeManager) -> dict[str, float] | None:
    known = rt.get(row.id)
    status = known.status if known is not None else {}
    teach = status.get("teach") or (row.metrics or {}).get("teach") or {}
    demo = teach.get("demonstration")
    return demo if isinstance(demo, dict) else None


@router.get("/sessions/{session_id}/recording", responses={404: {"description": "none yet"}})
def read_recording(row: OwnedSession, rt: RuntimeDep) -> RecordingPublic:
    """The session's recorded positions (at most 2000 samples, evenly picked)."""
    t, q = _recorded(rt, row)
    pick = np.unique(np.linspace(0, t.size - 1, min(t.size, PLOT_POINTS)).round().astype(int))
    return RecordingPublic(
        session_id=row.id,
        start_s=round(float(t[0]), 4),
        end_s=round(float(t[-1]), 4),
        t=[round(float(x), 4) for x in t[pick]],
        q=[[round(float(v), 6) for v in r] for r in q[pick]],
        demonstration=_demonstration(row, rt),
    )


def _window(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """The samples of the trim ``[start, end]``; ``InputInvalid`` naming the field."""
    first, last = float(t[0]), float(t[-1])
    where = tr(
        "the recording runs from {first} s to {last} s",
        first=fmt(first, ".2f"),
        last=fmt(last, ".2f"),
    )
    errors: list[FieldError] = []

    def wrong(field: str, template: str, t: float) -> None:
        errors.append(FieldError((field,), tr(template, t=fmt(t), where=where)))

    if start < first - EDGE_S:
        wrong("start_s", N_("{t} s is before the recording: {where}"), start)
    if start > last + EDGE_S:
        wrong("start_s", N_("{t} s is after the recording: {where}"), start)
    if end > last + EDGE_S:
        wrong("end_s", N_("{t} s is after the recording ends: {where}"), end)
    if end < first - EDGE_S:
        wrong("end_s", N_("{t} s is before the recording: {where}"), end)
    if not errors and end <= start:
        errors.append(
            FieldError(
                ("end_s",),
                tr(
                    "the end ({end} s) must come after the start ({start} s)",
                    end=fmt(end),
                    start=fmt(start),
                ),
            )
        )
    elif not errors and end - start < MIN_WINDOW_S:
        errors.append(
            FieldError(
                ("end_s",),
                tr(
                    "from {start} s to {end} s is {length} s: an exercise needs at least "
                    "{min} s of the recording",
                    start=fmt(start),
                    end=fmt(end),
                    length=fmt(end - start, ".2f"),
                    min=fmt(MIN_WINDOW_S),
                ),
            )
        )
    if errors:
        raise InputInvalid(errors)
    inside = np.flatnonzero((t >= start - 1e-9) & (t <= end + 1e-9))
    if inside.size < 2:  # pragma: no cover - the length check above needs > 50 samples
        raise InputInvalid.one("end_s", tr("the window holds no recorded movement"))
    return inside


def smooth_and_fit(
    t: np.ndarray,
    q: np.ndarray,
    tolerance: float,
    lower: np.ndarray,
    upper: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
    """The recording ``(t, q [rad])`` smoothed within ``tolerance`` [rad] RMS
    (``control.smoothing.smooth``), then fitted into ``[lower, upper]`` less the fitting
    margin and the ``velocity``/``acceleration`` limits (``fit_into_limits``): the
    waypoints ``(t, q)``, the RMS per joint and the fit (plain data: a worker process
    runs it)."""
    s = smooth(t, q, tolerance)
    fit = fit_into_limits(
        s.t,
        s.q,
        "clamped",
        lower,
        upper,
        velocity,
        acceleration,
        math.radians(service.FIT_MARGIN_DEG),
    )
    return fit.t, fit.q, s.rms, fit


@router.post(
    "/sessions/{session_id}/recording",
    status_code=201,
    responses={
        404: {"description": "not found, not yours, or nothing recorded yet"},
        422: {"description": "a trim that is reversed, empty, too short or beyond the recording"},
    },
)
def save_recording(
    body: RecordingSave, row: OwnedSession, user: CurrentUser, db: SessionDep, request: Request
) -> RecordingResult:
    """The recording between ``start_s`` and ``end_s``, smoothed and fitted into the
    patient's limits, saved as a custom exercise (at rest at both ends)."""
    rt = request.app.state.runtime
    if not isinstance(rt, RuntimeManager):
        raise HTTPException(503, tr("the control runtime is not configured on this server"))
    t, q = _recorded(rt, row)
    idx = _window(t, body.start_s, body.end_s)
    patient = _patient(db, row)
    robot = load_robot(DEVICE, service.patient_profile(patient))
    limits = service.patient_limits(robot, patient)
    try:
        ts, qs, rms, fit = workers.run(
            smooth_and_fit,
            t[idx] - t[idx[0]],
            q[idx],
            math.radians(body.smoothing),
            limits.lower,
            limits.upper,
            limits.velocity,
            limits.acceleration,
        )
    except TrajectoryError as e:
        raise InputInvalid.one(
            "start_s", tr("this recording cannot be an exercise: {why}", why=e)
        ) from None
    raw = [
        service.RawWaypoint(("waypoints", i), f"waypoints[{i}]", float(tt), np.degrees(qq).tolist())
        for i, (tt, qq) in enumerate(zip(ts, qs, strict=True))
    ]
    detail = _store(
        db,
        user,
        raw,
        name=body.name,
        description=body.description
        or tr(
            "Recorded in session {id} ({start}–{end} s), smoothed",
            id=row.id,
            start=fmt(body.start_s),
            end=fmt(body.end_s),
        ),
        units="deg",
        bc="clamped",
        source="json",
        extra={
            "recorded_from": row.id,
            "start_s": body.start_s,
            "end_s": body.end_s,
            "smoothing_deg": body.smoothing,
            "patient_id": patient.id,
        },
    )
    new = service.find(db, user, detail.id)
    assert new is not None
    return RecordingResult(
        exercise=detail,
        rms_deg=[round(math.degrees(float(r)), 4) for r in rms],
        time_scale=round(float(fit.time_scale), 6),
        joints=[
            {
                "joint": j + 1,
                "scale": round(float(fit.scale[j]), 6),
                "from_deg": [round(math.degrees(fit.a[j]), 3), round(math.degrees(fit.b[j]), 3)],
                "to_deg": [round(math.degrees(fit.lo[j]), 3), round(math.degrees(fit.hi[j]), 3)],
            }
            for j in range(qs.shape[1])
        ],
        validation=service.validate_for_patient(new, patient),
    )
