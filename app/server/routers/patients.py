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

from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from ...runtime.manager import RuntimeManager, RuntimeUnavailable
from .. import audit
from ..models import Patient, TherapySession, User
from ..schemas import (
    IdPath,
    LimitQuery,
    OffsetQuery,
    Page,
    PatientCreate,
    PatientPublic,
    PatientUpdate,
)
from ..security import CurrentUser, SessionDep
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
)


def owned_patient(patient_id: IdPath, user: CurrentUser, session: SessionDep) -> Patient:
    """The patient, if ``user`` may see it; otherwise 404, as if it did not exist."""
    patient = session.get(Patient, patient_id)
    if patient is None or (user.role != "admin" and patient.therapist_id != user.id):
        raise HTTPException(404, f"patient {patient_id} not found")
    return patient


OwnedPatient = Annotated[Patient, Depends(owned_patient)]


def _owner(session: Session, user: User, therapist_id: int | None) -> int:
    """Whom the patient belongs to: the caller, or (admins only) another active user."""
    if therapist_id is None or therapist_id == user.id:
        return user.id
    if user.role != "admin":
        raise HTTPException(403, "a therapist can only own patients themself")
    owner = session.get(User, therapist_id)
    if owner is None or not owner.active:
        raise InputInvalid.one("therapist_id", f"no active user with id {therapist_id}")
    return owner.id


def _code_free(
    session: Session, user: User, code: str, owner: int, patient_id: int | None = None
) -> None:
    """409 if ``owner`` already has another patient with ``code`` (codes are per therapist)."""
    taken = session.scalars(
        select(Patient.id).where(Patient.therapist_id == owner, Patient.code == code)
    ).first()
    if taken is not None and taken != patient_id:
        whose = "you already have" if owner == user.id else f"user {owner} already has"
        raise HTTPException(409, f"{whose} a patient with code {code!r}")


@router.get("")
def list_patients(
    user: CurrentUser, session: SessionDep, limit: LimitQuery = 100, offset: OffsetQuery = 0
) -> Page[PatientPublic]:
    query = select(Patient)
    if user.role != "admin":
        query = query.where(Patient.therapist_id == user.id)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(Patient.id).limit(limit).offset(offset)).all()
    return Page(
        items=[PatientPublic.model_validate(p) for p in rows],
        total=total,
        limit=limit,
        offset=offset,
    )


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
    return PatientPublic.model_validate(patient)


@router.get("/{patient_id}", responses=NOT_FOUND)
def read_patient(patient: OwnedPatient) -> PatientPublic:
    return PatientPublic.model_validate(patient)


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
        except RuntimeUnavailable as exc:
            raise HTTPException(
                503,
                f"session {sid} is live and did not confirm the narrowed range of motion "
                f"({exc}); the edit was not saved: stop the session, then edit again",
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
    return PatientPublic.model_validate(patient)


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
            409, f"patient {patient.id} has {sessions} session(s), which are kept as records"
        )
    audit.record(session, user, "patient.delete", f"patient:{patient.id}", {"code": patient.code})
    session.delete(patient)
    session.commit()
    return Response(status_code=204)
