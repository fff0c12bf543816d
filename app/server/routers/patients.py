"""``/patients``: pseudonymous patients with their range of motion inside the device limits.

- A therapist sees, changes and deletes only their own patients; anyone else's is
  404, exactly as if it did not exist. Admins see all and may give a patient to
  another user (``therapist_id``).
- Every write is validated as a whole record by ``validation.validate_patient``
  (after a PATCH is merged), so a partial change cannot break a cross-field rule.
- Audited: ``patient.create``, ``patient.delete``, ``patient.limits`` (range-of-motion
  edits, old and new values, and ``live``: what each live session of the patient now
  checks; a narrowed range applies to them at once, a widened one at the next session),
  ``patient.update`` (other fields, by name only: notes and body data are not copied
  into the audit), ``patient.reassign``.
- A patient with sessions cannot be deleted (409): the sessions are clinical records.
- Patient codes are unique **per therapist** (``(therapist_id, code)``): two clinics'
  therapists may both use ``PB-001``, and a taken code's 409 is about the caller's own
  (or, for an admin, the named owner's) patients only, so it reveals nothing of anyone
  else's. Reassigning a patient needs its code to be free at the new owner.
"""

from __future__ import annotations

import math
from datetime import UTC, date, datetime, time, timedelta
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from sqlalchemy import ColumnElement, Select, func, or_, select
from sqlalchemy.orm import Session

from ...runtime.manager import RuntimeManager, RuntimeUnavailable, SessionEnded
from .. import audit
from .. import exercises as ex
from ..i18n import tr
from ..models import Patient, TherapySession, User
from ..schemas import (
    IdPath,
    LimitQuery,
    OffsetQuery,
    Page,
    PatientCreate,
    PatientPublic,
    PatientSort,
    PatientUpdate,
    Progress,
    ProgressExercise,
    ProgressSession,
    SearchQuery,
)
from ..security import CurrentUser, SessionDep, SettingsDep
from ..validation import InputInvalid, device_limits, validate_patient

router = APIRouter(prefix="/patients", tags=["patients"])

NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "not found, or not yours"}}
LIMIT_FIELDS = ("rom_lower_deg", "rom_upper_deg")
EDITABLE = (
    "code",
    "height_m",
    "mass_kg",
    "arm_side",
    "upper_arm_m",
    "forearm_m",
    "rom_lower_deg",
    "rom_upper_deg",
    "mas_level",
    "notes",
    "diagnosis",
    "affected_side",
)


def owned_patient(patient_id: IdPath, user: CurrentUser, session: SessionDep) -> Patient:
    """The patient, if ``user`` may see it; otherwise 404, as if it did not exist."""
    patient = session.get(Patient, patient_id)
    if patient is None or (user.role != "admin" and patient.therapist_id != user.id):
        raise HTTPException(404, tr("patient {id} not found", id=patient_id))
    return patient


OwnedPatient = Annotated[Patient, Depends(owned_patient)]


def _owner(session: Session, user: User, therapist_id: int | None) -> int:
    """Whom the patient belongs to: the caller, or (admins only) another active user."""
    if therapist_id is None or therapist_id == user.id:
        return user.id
    if user.role != "admin":
        raise HTTPException(403, tr("a therapist can only own patients themself"))
    owner = session.get(User, therapist_id)
    if owner is None or not owner.active:
        raise InputInvalid.one("therapist_id", tr("no active user with id {id}", id=therapist_id))
    return owner.id


def _code_free(
    session: Session, user: User, code: str, owner: int, patient_id: int | None = None
) -> None:
    """409 if ``owner`` already has another patient with ``code`` (codes are per therapist)."""
    taken = session.scalars(
        select(Patient.id).where(Patient.therapist_id == owner, Patient.code == code)
    ).first()
    if taken is not None and taken != patient_id:
        if owner == user.id:
            raise HTTPException(
                409, tr("you already have a patient with code {code}", code=repr(code))
            )
        raise HTTPException(
            409, tr("user {id} already has a patient with code {code}", id=owner, code=repr(code))
        )


def _last_session() -> Any:
    """Per patient, when its most recent session started (sessions never started: none)."""
    return (
        select(
            TherapySession.patient_id.label("patient_id"),
            func.max(TherapySession.started_at).label("at"),
        )
        .group_by(TherapySession.patient_id)
        .subquery()
    )


def _with_last(session: Session, query: Select[Patient, datetime | None]) -> list[PatientPublic]:
    out = []
    for patient, last in session.execute(query):
        item = PatientPublic.model_validate(patient)
        item.last_session_at = last  # max() keeps the column's type: aware UTC
        out.append(item)
    return out


def public(session: Session, patient: Patient) -> PatientPublic:
    """The patient as the API shows it, with the start of its last session."""
    last = _last_session()
    query = (
        select(Patient, last.c.at)
        .outerjoin(last, last.c.patient_id == Patient.id)
        .where(Patient.id == patient.id)
    )
    return _with_last(session, query)[0]


def _like(text: str) -> str:
    """``text`` as a LIKE pattern matching it anywhere, its own ``%``/``_`` taken literally."""
    escaped = text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return f"%{escaped}%"


@router.get("")
def list_patients(
    user: CurrentUser,
    session: SessionDep,
    limit: LimitQuery = 100,
    offset: OffsetQuery = 0,
    q: SearchQuery = "",
    sort: Annotated[PatientSort, Query(description="a leading - sorts descending")] = "created",
) -> Page[PatientPublic]:
    """The caller's patients (an admin's: all). ``q`` keeps those whose code or diagnosis
    contains it (any case); ``sort``: ``code``, ``last_session`` (the most recent
    session's start; never-seen patients last) or ``created``, ``-`` for descending."""
    last = _last_session()
    query = select(Patient, last.c.at).outerjoin(last, last.c.patient_id == Patient.id)
    if user.role != "admin":
        query = query.where(Patient.therapist_id == user.id)
    if q.strip():
        pattern = _like(q.strip())
        query = query.where(
            or_(
                Patient.code.ilike(pattern, escape="\\"),
                Patient.diagnosis.ilike(pattern, escape="\\"),
            )
        )
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    key = sort.removeprefix("-")
    column: ColumnElement[Any] = {
        "code": func.lower(Patient.code),
        "last_session": last.c.at,
        "created": Patient.created_at,
    }[key]
    ordered = column.desc() if sort.startswith("-") else column.asc()
    order = [last.c.at.is_(None), ordered] if key == "last_session" else [ordered]
    tie = Patient.id.desc() if sort.startswith("-") else Patient.id.asc()
    rows = _with_last(session, query.order_by(*order, tie).limit(limit).offset(offset))
    return Page(items=rows, total=total, limit=limit, offset=offset)


@router.post("", status_code=201, responses={409: {"description": "code taken"}})
def create_patient(body: PatientCreate, user: CurrentUser, session: SessionDep) -> PatientPublic:
    lim = device_limits()
    values: dict[str, Any] = body.model_dump(exclude={"therapist_id"})
    if body.rom_lower_deg is None:
        values["rom_lower_deg"] = list(lim.lower_deg)
    if body.rom_upper_deg is None:
        values["rom_upper_deg"] = list(lim.upper_deg)
    validate_patient(values)
    owner = _owner(session, user, body.therapist_id)
    _code_free(session, user, body.code, owner)
    patient = Patient(**values, therapist_id=owner)
    session.add(patient)
    session.flush()
    audit.record(
        session,
        user,
        "patient.create",
        f"patient:{patient.id}",
        {
            "code": patient.code,
            "therapist_id": owner,
            "rom_lower_deg": patient.rom_lower_deg,
            "rom_upper_deg": patient.rom_upper_deg,
        },
    )
    session.commit()
    return public(session, patient)


@router.get("/{patient_id}", responses=NOT_FOUND)
def read_patient(patient: OwnedPatient, session: SessionDep) -> PatientPublic:
    return public(session, patient)


def _tighten_live(
    runtime: Any, session: Session, patient_id: int, lower: list[float], upper: list[float]
) -> list[dict[str, Any]]:
    """Give every live session of the patient the narrowed range of motion, at once
    (``app.runtime.supervisor.Supervisor.limits``: only the narrowing applies, a widened
    range waits for the next session); what each one now checks, for the audit.

    Before the edit is saved: a live session that cannot take it (the runtime does not
    answer) makes the edit a 503 and nothing is saved, so the record never shows a range
    that a running session does not respect."""
    if not isinstance(runtime, RuntimeManager):
        return []
    ids = session.scalars(
        select(TherapySession.id).where(TherapySession.patient_id == patient_id)
    ).all()
    applied = []
    for sid in ids:
        if runtime.live(sid) is None:
            continue
        try:
            now = runtime.limits(sid, lower, upper)
        except SessionEnded:
            continue  # it ended meanwhile: nothing drives the arm, the next one reads the edit
        except RuntimeUnavailable as exc:
            raise HTTPException(
                503,
                tr(
                    "session {id} is live and did not confirm the narrowed range of motion "
                    "({why}); the edit was not saved: stop the session, then edit again",
                    id=sid,
                    why=exc,
                ),
            ) from None
        waits = [
            j + 1
            for j in range(len(lower))
            if lower[j] < now["lower_deg"][j] - 1e-3 or upper[j] > now["upper_deg"][j] + 1e-3
        ]
        applied.append(
            {
                "session": sid,
                "state": now["state"],
                "lower_deg": now["lower_deg"],
                "upper_deg": now["upper_deg"],
                "waits_for_next_session": waits,  # joints (1-based) widened: not applied
            }
        )
    return applied


@router.patch(
    "/{patient_id}",
    responses={
        **NOT_FOUND,
        409: {"description": "code taken"},
        503: {"description": "a live session did not take the narrowed range of motion"},
    },
)
def update_patient(
    body: PatientUpdate,
    patient: OwnedPatient,
    user: CurrentUser,
    session: SessionDep,
    request: Request,
) -> PatientPublic:
    """Edit a patient. A range of motion narrowed while one of the patient's sessions
    runs applies to that session at once (its safety layer); a widened one at the next
    session. Both are audited (``patient.limits``, with ``live``: what each live session
    now checks)."""
    sent = body.model_dump(exclude_unset=True)
    merged = {name: getattr(patient, name) for name in EDITABLE}
    merged.update({k: v for k, v in sent.items() if k != "therapist_id"})
    validate_patient(merged)
    owner = patient.therapist_id
    if "therapist_id" in sent:
        owner = _owner(session, user, sent["therapist_id"])
    if merged["code"] != patient.code or owner != patient.therapist_id:
        _code_free(session, user, merged["code"], owner, patient.id)
    if owner != patient.therapist_id:
        audit.record(
            session,
            user,
            "patient.reassign",
            f"patient:{patient.id}",
            {"from": patient.therapist_id, "to": owner},
        )
        patient.therapist_id = owner
    changed = [n for n in EDITABLE if merged[n] != getattr(patient, n)]
    limits = [n for n in changed if n in LIMIT_FIELDS]
    if limits:
        live = _tighten_live(
            request.app.state.runtime,
            session,
            patient.id,
            list(merged["rom_lower_deg"]),
            list(merged["rom_upper_deg"]),
        )
        detail: dict[str, Any] = {
            n: {"from": getattr(patient, n), "to": merged[n]} for n in LIMIT_FIELDS
        }
        audit.record(
            session, user, "patient.limits", f"patient:{patient.id}", {**detail, "live": live}
        )
    others = [n for n in changed if n not in LIMIT_FIELDS]
    if others:
        audit.record(session, user, "patient.update", f"patient:{patient.id}", {"fields": others})
    for name in changed:
        setattr(patient, name, merged[name])
    session.commit()
    return public(session, patient)


@router.delete(
    "/{patient_id}",
    status_code=204,
    responses={**NOT_FOUND, 409: {"description": "the patient has sessions"}},
)
def delete_patient(patient: OwnedPatient, user: CurrentUser, session: SessionDep) -> Response:
    sessions = session.scalar(
        select(func.count())
        .select_from(TherapySession)
        .where(TherapySession.patient_id == patient.id)
    )
    if sessions:
        raise HTTPException(
            409,
            tr(
                "patient {id} has {n} session(s), which are kept as records",
                id=patient.id,
                n=sessions,
            ),
        )
    audit.record(session, user, "patient.delete", f"patient:{patient.id}", {"code": patient.code})
    session.delete(patient)
    session.commit()
    return Response(status_code=204)


FIRST_DAY, LAST_DAY = date(1900, 1, 1), date(9998, 12, 31)
"""The days ``from``/``to`` may name (beyond them, a day's UTC bounds would overflow)."""


def _degrees(values: Any) -> list[float] | None:
    if not isinstance(values, list) or not values:
        return None
    return [round(math.degrees(float(v)), 4) for v in values]


def _rms_error_deg(metrics: dict[str, Any]) -> list[float] | None:
    """The RMS tracking error per joint [deg]: √(ISE / T), ISE in rad²·s (control.metrics)."""
    ise, duration = metrics.get("ise"), metrics.get("duration")
    if not isinstance(ise, list) or not ise or not duration or duration <= 0:
        return None
    return [round(math.degrees(math.sqrt(max(float(v), 0.0) / duration)), 4) for v in ise]


def _progress_item(row: TherapySession, names: dict[str, str], zone: Any) -> ProgressSession:
    m = row.metrics or {}
    lo, hi = m.get("rom_min_deg"), m.get("rom_max_deg")
    rom: tuple[list[float], list[float]] | None = None
    if isinstance(lo, list) and isinstance(hi, list) and len(lo) == len(hi) and lo:
        rom = [float(v) for v in lo], [float(v) for v in hi]
    duration = None
    if row.started_at is not None and row.ended_at is not None:
        duration = (row.ended_at - row.started_at).total_seconds()
    assistance = (row.loop_health or {}).get("assistance")
    participation = m.get("participation")
    assert row.started_at is not None
    return ProgressSession(
        session_id=row.id,
        date=row.started_at.astimezone(zone).date().isoformat(),
        started_at=row.started_at,
        ended_at=row.ended_at,
        state=row.state,
        mode=row.mode,
        assistance=float(assistance) if isinstance(assistance, int | float) else None,
        controller=row.controller,
        exercises=[
            ProgressExercise(
                exercise_id=item["exercise_id"],
                name=names.get(item["exercise_id"], item["exercise_id"]),
                repetitions=int(item["repetitions"]),
                speed=float(item["speed"]),
            )
            for item in row.exercises
        ],
        duration_s=duration,
        repetitions_done=row.repetitions_done,
        rom_min_deg=rom[0] if rom else None,
        rom_max_deg=rom[1] if rom else None,
        rom_range_deg=[round(b - a, 2) for a, b in zip(*rom, strict=True)] if rom else None,
        tracking_error_rms_deg=_rms_error_deg(m),
        tracking_error_max_deg=_degrees(m.get("max_abs_error")),
        participation=float(participation) if isinstance(participation, int | float) else None,
        pain_before=row.pain_before,
        pain_after=row.pain_after,
        fatigue=row.fatigue,
        notes=row.notes,
        signed_off_by=row.signed_off_by,
        signed_off_at=row.signed_off_at,
    )


def _exercise_names(session: Session, user: User, rows: list[TherapySession]) -> dict[str, str]:
    names: dict[str, str] = {}
    for xid in {item["exercise_id"] for row in rows for item in row.exercises}:
        entry = ex.find(session, user, xid)
        if entry is not None and entry.spec is not None:
            names[xid] = ex.builtin_words(entry.spec)[0]
        elif entry is not None and entry.row is not None:
            names[xid] = entry.row.name
    return names


@router.get("/{patient_id}/progress", responses={**NOT_FOUND, 422: {"description": "bad dates"}})
def patient_progress(
    patient: OwnedPatient,
    user: CurrentUser,
    session: SessionDep,
    settings: SettingsDep,
    date_from: Annotated[
        date | None, Query(alias="from", description="first day (YYYY-MM-DD, the clinic's)")
    ] = None,
    date_to: Annotated[
        date | None, Query(alias="to", description="last day, included (YYYY-MM-DD)")
    ] = None,
) -> Progress:
    """The patient's course of therapy: every therapy session that started, oldest
    first, with what it did and the clinician's scores (an assessment's run or a teach
    run has no plan: it is not a therapy session, and the assessments list it).
    ``from``/``to`` are days of the clinic's calendar (``EXOREHAB_CLINIC_TZ``), both
    included; each session's ``date`` too."""
    for name, day in (("from", date_from), ("to", date_to)):
        if day is not None and not FIRST_DAY <= day <= LAST_DAY:
            raise InputInvalid.one(name, tr("{day} is not a day of a course of therapy", day=day))
    if date_from is not None and date_to is not None and date_from > date_to:
        raise InputInvalid.one(
            "to",
            tr(
                "the last day ({last}) is before the first day ({first})",
                last=date_to,
                first=date_from,
            ),
        )
    zone = settings.clinic_zone
    query = select(TherapySession).where(
        TherapySession.patient_id == patient.id, TherapySession.started_at.is_not(None)
    )
    if date_from is not None:
        start = datetime.combine(date_from, time(), zone).astimezone(UTC)
        query = query.where(TherapySession.started_at >= start)
    if date_to is not None:
        end = datetime.combine(date_to + timedelta(days=1), time(), zone).astimezone(UTC)
        query = query.where(TherapySession.started_at < end)
    rows = [
        r
        for r in session.scalars(query.order_by(TherapySession.started_at, TherapySession.id))
        if r.exercises
    ]
    names = _exercise_names(session, user, rows)
    return Progress(
        patient_id=patient.id,
        code=patient.code,
        time_zone=settings.clinic_tz,
        date_from=date_from,
        date_to=date_to,
        sessions=[_progress_item(r, names, zone) for r in rows],
    )
