"""Assessments with the robot (``/patients/{id}/assessments``).

- ``POST /patients/{id}/assessments`` ``{"kind", "joints", "clock"}``: runs a guided
  protocol as a session of its own (a ``sessions`` row, the runtime's mode
  ``assessment``: the same control process, safety layer, e-stop listener, status
  stream and timeline as a therapy session; ``control.assessment``). ``joints`` are
  1-based (1 = J1 … 7 = J7), each once, in the order they are assessed. ``kind``:

  - ``"rom-active"``: the robot is transparent on one joint at a time (its own
    dynamics compensated) and the patient moves it as far as they can each way;
  - ``"rom-passive"``: the patient relaxes; the robot moves one joint at a time at
    10°/s toward each end until the patient's resistance (their estimated torque
    against the sweep above 3/3/2/2/1/1/1 N·m, J1–J7, beyond its value at rest) or
    the device's limit, then brings it back; the therapist's STOP ends it at once;
  - ``"strength"``: isometric strength — the robot moves each joint to the middle of
    the patient's range and holds it still while the patient pushes as hard as they
    can, 4 s toward each end.

  For the ROM kinds the safety layer checks the *device's* limits (the purpose is to
  find the patient's range), at the same margins; for strength, the patient's.
  Bad input is a 422 in words: no joint, a joint the device lacks, one named twice.
- ``GET /patients/{id}/assessments``: the patient's assessments, newest first;
  ``GET …/{aid}``: one, with its run's state, progress and the instruction in force.
- ``POST …/{aid}/accept`` ``{"rom_lower_deg"?, "rom_upper_deg"?}``: the therapist
  accepts the proposed range of motion, or their edit of it (7 values each), into the
  patient's record: validated as any patient edit, applied at once to the patient's
  live sessions if narrower, and audited (``patient.limits`` with the assessment's id,
  and ``assessment.accept``).

The results come from the run's last status (``metrics["assessment"]``, kept on the
session row when it ends), 7 values per list (J1–J7, ``None`` where not assessed):

- ROM (:class:`RomResults`): ``lower_deg``, ``upper_deg`` — the range measured [deg];
  passive only, ``lower_end``, ``upper_end`` — what ended each sweep: ``"resistance"``
  (the patient's) or ``"limit"`` (the device's limit came first);
- strength (:class:`StrengthResults`): ``up_nm``, ``down_nm`` — the peak sustained
  torque (the largest 0.5 s mean) toward the upper and the lower end [N·m];
  ``pose_deg`` — the test pose; ``moved_deg`` — how far the joint moved from it.

A completed run stores them; so does a passive ROM or strength run the therapist
stopped (what was measured before the stop: a passive sweep stopped midway has no
value at that end); a stopped active ROM stores none (its extremes so far are no
range). A ROM
result proposes the patient's range of motion: the measured range on the assessed
joints (both ends measured), rounded inward to whole degrees and inside the device's
limits; every other joint keeps the patient's value. A strength result is stored and
shown; it proposes no limits (accepting it answers 409).
"""

from __future__ import annotations

import dataclasses
import math
from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Request
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select

from ...runtime.manager import Refusal
from .. import audit
from ..i18n import N_, tr, words
from ..models import Assessment, Patient, TherapySession, utcnow
from ..schemas import Degrees, IdPath, StrictBody
from ..security import CurrentUser, SessionDep
from ..validation import (
    JOINT_WORDS,
    FieldError,
    InputInvalid,
    device_limits,
    fault_words,
    joint_word,
    validate_patient,
)
from .patients import OwnedPatient, _tighten_live
from .sessions import RuntimeDep, _spec, refusal

router = APIRouter(prefix="/patients/{patient_id}/assessments", tags=["assessments"])

ROM_KINDS = ("rom-active", "rom-passive")
"""The kinds that measure a range of motion (and propose the patient's)."""
CONTROLLER = "rbf-ftsmc-pp"
ENDED = ("completed", "stopped", "faulted", "aborted")
KEPT = ("completed", "stopped")
"""The ends of a run whose results are stored (a stop keeps what was measured)."""


class AssessmentCreate(StrictBody):
    kind: Literal["rom-active", "rom-passive", "strength"] = Field(
        description="active range of motion, passive range of motion, isometric strength"
    )
    joints: list[int] = Field(
        max_length=7,
        description="the joints to assess, 1-based (1 = J1 … 7 = J7), each once, in order",
    )
    clock: Literal["realtime", "fast"] = "realtime"


def _check_joints(joints: list[int]) -> None:
    """The joints in words: at least one, each the device's, each once (422)."""
    n = len(JOINT_WORDS)
    every = tr("1 ({first}) to {n} ({last})", first=joint_word(1), n=n, last=joint_word(n))
    if not joints:
        raise InputInvalid.one(
            "joints", tr("choose at least one joint to assess: {every}", every=every)
        )
    errors: list[FieldError] = []
    for i, j in enumerate(joints):
        if not 1 <= j <= n:
            msg = tr("{j} is not one of the device's joints: {every}", j=j, every=every)
            errors.append(FieldError(("joints", i), msg, ctx={"joint": j}))
        elif joints.index(j) != i:
            msg = tr(
                "{joint} (J{j}) is named twice: name each joint once", joint=joint_word(j), j=j
            )
            errors.append(FieldError(("joints", i), msg, ctx={"joint": j}))
    if errors:
        raise InputInvalid(errors)


Ends = list[Literal["resistance", "limit"] | None]
PerJoint = list[float | None]


class RomResults(BaseModel):
    """A range of motion measured (7 values each, ``None`` where not assessed)."""

    lower_deg: PerJoint = Field(description="the lower end reached [deg]")
    upper_deg: PerJoint = Field(description="the upper end reached [deg]")
    lower_end: Ends | None = Field(
        None, description="passive only: what ended the sweep to the lower end"
    )
    upper_end: Ends | None = Field(
        None, description="passive only: what ended the sweep to the upper end"
    )


class StrengthResults(BaseModel):
    """Isometric strength (7 values each, ``None`` where not assessed)."""

    up_nm: PerJoint = Field(description="peak sustained torque toward the upper end [N·m]")
    down_nm: PerJoint = Field(description="peak sustained torque toward the lower end [N·m]")
    pose_deg: PerJoint = Field(description="the test pose (mid-range) [deg]")
    moved_deg: PerJoint = Field(description="the largest movement from the pose [deg]")


class AssessmentAccept(StrictBody):
    """The range to write into the patient's record (7 values each, degrees); omitted:
    the assessment's proposal."""

    rom_lower_deg: Degrees | None = None
    rom_upper_deg: Degrees | None = None


class AssessmentPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    patient_id: int
    session_id: int | None
    kind: str
    joints: list[int]  # 1-based
    created_at: datetime
    state: str = "idle"  # the run's (the session's) state
    progress: float = 0.0
    fault: str | None = None
    estop_url: str | None = None
    instruction: str | None = None  # what the patient is asked to do now, in words
    results: RomResults | StrengthResults | None = None
    proposed_lower_deg: list[float] | None = None
    proposed_upper_deg: list[float] | None = None
    accepted_lower_deg: list[float] | None = None
    accepted_upper_deg: list[float] | None = None
    accepted_at: datetime | None = None
    device_lower_deg: list[float] = Field(
        default_factory=list, description="the device's limits, for showing a range against"
    )
    device_upper_deg: list[float] = Field(default_factory=list)


def _results(kind: str, values: dict[str, Any]) -> RomResults | StrengthResults:
    if kind in ROM_KINDS:
        return RomResults.model_validate(values)
    return StrengthResults.model_validate(values)


def _instruction(phase: dict[str, Any] | None) -> str | None:
    """The phase in force (``control.assessment.Phase``) in the therapist's words."""
    if not phase:
        return None
    j, d = int(phase["joint"]), int(phase["direction"])
    name, action = joint_word(j + 1), phase.get("action", "move")
    way = tr("up (+)") if d > 0 else tr("down (−)")
    # what to relax: "elbow", "shoulder", "wrist"… (the English word's first word)
    english = JOINT_WORDS[j] if 0 <= j < len(JOINT_WORDS) else name
    part = english.split()[0].lower()
    which = "" if part == english.lower() else f" ({name})"
    part = words("part", part)
    if action == "passive":
        template = N_("Relax your {part}: the robot moves it slowly {way}{which}")
    elif action == "return":
        template = N_("Relax your {part}: the robot brings it back{which}")
    elif action == "position":
        template = N_("Relax your {part}: the robot moves it to the test position{which}")
    elif action == "push":
        template = (
            N_("{joint}: push up as hard as you can")
            if d > 0
            else N_("{joint}: push down as hard as you can")
        )
    elif action == "rest" or d == 0:
        template = N_("{joint}: rest")
    else:
        template = N_("{joint}: move as far as you can, {way}")
    return tr(template, part=part, way=way, which=which, joint=name)


def proposal(
    results: dict[str, Any], lower: list[float], upper: list[float]
) -> tuple[list[float], list[float]]:
    """The proposed range (7,) each [deg]: the measured range where assessed, rounded
    inward to whole degrees and inside the device's limits; elsewhere ``lower``/``upper``."""
    dev = device_limits()
    lo, hi = list(lower), list(upper)
    for j, (a, b) in enumerate(zip(results["lower_deg"], results["upper_deg"], strict=True)):
        if a is None or b is None:
            continue
        lo[j] = float(max(math.ceil(a - 1e-6), math.ceil(dev.lower_deg[j])))
        hi[j] = float(min(math.floor(b + 1e-6), math.floor(dev.upper_deg[j])))
    return lo, hi


def _refresh(db: Any, a: Assessment, patient: Patient, rt: Any) -> AssessmentPublic:
    """The public view, with the run's live state; stores the results once it completed."""
    out = AssessmentPublic.model_validate(a)
    out.joints = list(a.joints)
    dev = device_limits()
    out.device_lower_deg, out.device_upper_deg = list(dev.lower_deg), list(dev.upper_deg)
    row = db.get(TherapySession, a.session_id) if a.session_id is not None else None
    if row is None:
        return out
    out.state, out.progress, out.fault = row.state, row.progress, row.fault
    known = rt.get(row.id) if rt is not None else None
    status: dict[str, Any] = known.status if known is not None else {}
    if known is not None and (known.alive or known.ended.is_set()):
        out.state = known.state
        out.progress = float(status.get("progress", out.progress))
        out.fault = status.get("fault", out.fault)
    reasons = [status.get("fault_reason"), (row.loop_health or {}).get("fault_reason")]
    out.fault = fault_words(out.fault, reasons)  # in the reader's language
    if rt is not None:
        out.estop_url = rt.estop_url(row.id)
    live = status.get("assessment") or {}
    if out.state not in ENDED:
        out.instruction = _instruction(live.get("phase"))
        if "progress" in live:
            out.progress = float(live["progress"])  # the protocol's (phases end early)
    if a.results is None and out.state in KEPT:
        # the runtime's last status if it has one, else the row's copy (which may be a
        # status from before the end): a completed run counts once its protocol played
        # to its end; a stopped one keeps what it had measured
        kept = (row.metrics or {}).get("assessment") or {}
        if out.state == "completed":
            found = live if live.get("done") else kept
            final = bool(found.get("done"))
        else:  # stopped: a passive sweep or a push says which ends it measured; an
            # active ROM's extremes so far are no range (the patient was midway)
            found, final = live or kept, a.kind != "rom-active"
        if final and found.get("results") is not None:
            a.results = found["results"]
            if a.kind in ROM_KINDS:
                a.proposed_lower_deg, a.proposed_upper_deg = proposal(
                    found["results"], patient.rom_lower_deg, patient.rom_upper_deg
                )
            db.commit()
            out = _refresh(db, a, patient, rt)
    elif a.results is None and out.state not in ENDED and live.get("results"):
        out.results = _results(a.kind, live["results"])  # so far
    if out.state == "completed" and a.results is not None:
        out.progress = 1.0
    return out


def owned_assessment(assessment_id: IdPath, patient: OwnedPatient, db: SessionDep) -> Assessment:
    a = db.get(Assessment, assessment_id)
    if a is None or a.patient_id != patient.id:
        raise HTTPException(404, tr("assessment {id} not found", id=assessment_id))
    return a


OwnedAssessment = Annotated[Assessment, Depends(owned_assessment)]


def _runtime_or_none(request: Request) -> Any:
    from ...runtime.manager import RuntimeManager

    rt = request.app.state.runtime
    return rt if isinstance(rt, RuntimeManager) else None


@router.post("", status_code=201, response_model=AssessmentPublic)
def start_assessment(
    body: AssessmentCreate,
    patient: OwnedPatient,
    user: CurrentUser,
    db: SessionDep,
    rt: RuntimeDep,
) -> AssessmentPublic:
    """Start an assessment on the simulated arm (answers once its run has started)."""
    _check_joints(body.joints)
    rom = body.kind in ROM_KINDS
    row = TherapySession(
        patient_id=patient.id,
        therapist_id=patient.therapist_id,
        mode="active",  # the patient moves; the runtime's mode is "assessment"
        exercises=[],
        controller=CONTROLLER,
        gains={},
        plant={"kind": "sim"},
        clock=body.clock,
        state="idle",
    )
    db.add(row)
    db.flush()
    a = Assessment(
        patient_id=patient.id,
        therapist_id=patient.therapist_id,
        session_id=row.id,
        kind=body.kind,
        joints=list(body.joints),
    )
    db.add(a)
    db.flush()
    detail = {"session_id": row.id, "kind": body.kind, "joints": list(body.joints)}
    audit.record(db, user, "assessment.start", f"assessment:{a.id}", detail)
    spec = dataclasses.replace(
        _spec(row, db, user, rt),  # the patient's range of motion, as for a session
        mode="assessment",
        assessment={"kind": body.kind, "joints": [j - 1 for j in body.joints]},
    )
    if rom:  # the device's limits: the assessment looks for the range (strength keeps
        # the patient's: its test pose is the middle of their range)
        spec = dataclasses.replace(spec, rom_lower_deg=None, rom_upper_deg=None)
    db.commit()
    aid, who, uid = a.id, user.username, user.id
    try:
        rt.launch(spec, "start", "idle", who=who, user_id=uid)
    except Refusal as exc:
        raise refusal(exc, N_("the control runtime could not start it: {why}")) from None
    fresh = db.get(Assessment, aid)
    assert fresh is not None
    return _refresh(db, fresh, patient, rt)


@router.get("", response_model=list[AssessmentPublic])
def list_assessments(
    patient: OwnedPatient, db: SessionDep, request: Request
) -> list[AssessmentPublic]:
    rows = db.scalars(
        select(Assessment).where(Assessment.patient_id == patient.id).order_by(Assessment.id.desc())
    ).all()
    rt = _runtime_or_none(request)
    return [_refresh(db, a, patient, rt) for a in rows]


@router.get("/{assessment_id}", response_model=AssessmentPublic)
def read_assessment(
    a: OwnedAssessment, patient: OwnedPatient, db: SessionDep, request: Request
) -> AssessmentPublic:
    return _refresh(db, a, patient, _runtime_or_none(request))


@router.post(
    "/{assessment_id}/accept",
    response_model=AssessmentPublic,
    responses={409: {"description": "no results yet"}},
)
def accept_assessment(
    body: AssessmentAccept,
    a: OwnedAssessment,
    patient: OwnedPatient,
    user: CurrentUser,
    db: SessionDep,
    request: Request,
) -> AssessmentPublic:
    """Write the proposed (or edited) range of motion into the patient's record."""
    rt = _runtime_or_none(request)
    _refresh(db, a, patient, rt)
    if a.kind not in ROM_KINDS:
        raise HTTPException(
            409,
            tr(
                "a strength assessment proposes no range of motion: its results are kept as "
                "they are"
            ),
        )
    if a.proposed_lower_deg is None or a.proposed_upper_deg is None:
        raise HTTPException(
            409, tr("this assessment has no results to accept (it has not completed)")
        )
    lower = list(body.rom_lower_deg if body.rom_lower_deg is not None else a.proposed_lower_deg)
    upper = list(body.rom_upper_deg if body.rom_upper_deg is not None else a.proposed_upper_deg)
    merged = {
        name: getattr(patient, name)
        for name in (
            "height_m",
            "mass_kg",
            "arm_side",
            "upper_arm_m",
            "forearm_m",
            "mas_level",
        )
    }
    merged.update(rom_lower_deg=lower, rom_upper_deg=upper)
    validate_patient(merged)
    # the patient's other live sessions take a narrowed range at once; the assessment's
    # own run has completed (its process may still be ending: not asked)
    others = db.scalars(
        select(TherapySession.id).where(
            TherapySession.patient_id == patient.id, TherapySession.id != a.session_id
        )
    ).all()
    busy = rt is not None and any(rt.live(sid) is not None for sid in others)
    live = _tighten_live(rt, db, patient.id, lower, upper) if busy else []
    audit.record(
        db,
        user,
        "patient.limits",
        f"patient:{patient.id}",
        {
            "rom_lower_deg": {"from": patient.rom_lower_deg, "to": lower},
            "rom_upper_deg": {"from": patient.rom_upper_deg, "to": upper},
            "live": live,
            "assessment": a.id,
        },
    )
    edited = lower != a.proposed_lower_deg or upper != a.proposed_upper_deg
    audit.record(
        db,
        user,
        "assessment.accept",
        f"assessment:{a.id}",
        {"edited": edited, "rom_lower_deg": lower, "rom_upper_deg": upper},
    )
    patient.rom_lower_deg, patient.rom_upper_deg = lower, upper
    a.accepted_lower_deg, a.accepted_upper_deg = lower, upper
    a.accepted_by = user.id
    a.accepted_at = utcnow()
    db.commit()
    return _refresh(db, a, patient, rt)
