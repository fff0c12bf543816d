"""Sessions: plan, run and review a therapy session (``/api/v1/sessions``).

- ``POST /``: create (``idle``), validated against the patient: every exercise
  against the patient's range of motion and predicted torque, the controller name
  and its gain overrides.
- ``POST /{id}/assistance {"level": 0..1}``: an assistive session's assistance level,
  changed live (audited; an ``assistance`` event of its timeline): :func:`set_assistance`.
- ``POST /{id}/start|pause|resume|stop|estop|rearm``: drive the state machine
  ``idle → armed → running ⇄ paused → completed | stopped | faulted | aborted``. An
  action not allowed in the current state answers 409 saying why. ``estop`` is
  accepted in every state. ``rearm`` never restarts motion: ``start`` must follow.
- ``PATCH /{id}``: the clinician's record: notes, pain (VAS) before and after, fatigue
  (Borg CR10), the therapist's sign-off (:func:`update_session`).
- ``GET /{id}``: state, fault (plain words), progress and loop health;
  ``GET /{id}/metrics``; ``GET /{id}/telemetry?format=csv|parquet`` (100 Hz);
  ``WS /{id}/stream?token=…``: live frames at ~30 Hz (a login token, or the session's
  viewing token: the patient screen).

WebSockets (this stream, and the 3D view's relay in ``app.server.routers.viewer``) are
authorised by :func:`socket_session`.
"""

from __future__ import annotations

import dataclasses
import io
import math
from collections.abc import Iterable
from datetime import datetime
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Query, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    FiniteFloat,
    StrictBool,
    StrictInt,
)
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

from control.base import InvalidGain
from control.controllers import CONTROLLER_NAMES
from control.gains import default_gains, with_overrides
from control.trajectories import TrajectoryError

from ...runtime.manager import (
    ACTIONS,
    IllegalTransition,
    LeaseConflict,
    Refusal,
    RuntimeManager,
    RuntimeUnavailable,
    SessionEnded,
    loop_health,
)
from ...runtime.spec import PlanItem, SessionSpec
from ...runtime.states import STATES
from ...runtime.targets import (
    Resolver,
    TargetRefused,
    check_target,
    parse_networks,
    system_resolver,
)
from ...runtime.telemetry import GROUPS, read_telemetry
from .. import audit
from .. import exercises as ex
from ..broadcast import Broadcasts, Read, Row, pump
from ..i18n import N_, tr, words
from ..models import Patient, TherapySession, User, utcnow
from ..schemas import (
    MAX_ID,
    POST_SESSION,
    SESSION_SCORES,
    Id,
    IdPath,
    Page,
    SessionUpdate,
    StrictBody,
)
from ..security import CurrentUser, SessionDep, SettingsDep, guard_socket, token_user
from ..settings import Settings
from ..validation import fault_words

router = APIRouter(prefix="/sessions", tags=["sessions"])


class PlanEntry(StrictBody):
    exercise_id: str = Field(min_length=1, max_length=64)
    repetitions: int = Field(1, ge=1, le=100)
    speed: float = Field(1.0, gt=0.0, le=4.0)
    rest_s: float = Field(
        0.0,
        ge=0.0,
        le=60.0,
        description="seconds of rest between repetitions, the arm held still at the "
        "exercise's start (neither movement nor tracking error)",
    )


class PlantSpec(StrictBody):
    kind: Literal["sim", "hardware"] = "sim"
    host: str | None = Field(None, max_length=255)
    port: int | None = Field(None, ge=1, le=65535)
    # hardware only: no fresh state for this long is a protective stop (the link's
    # default, 10 ms, suits a dedicated real-time network; a shared one may need more)
    stale_ms: int | None = Field(None, ge=5, le=100)
    # simulated plant only: the simulated patient tries to do the plan, moving this
    # share of each movement (0: does not move; 1: the whole movement;
    # plant.human.ExerciseFollowing); null: the patient stays passive
    patient_capability: float | None = Field(None, ge=0.0, le=1.0)


def _finite_gain(value: Any) -> Any:
    """A clear message for a non-finite gain (Python's JSON reader takes ``Infinity``)."""
    values = value if isinstance(value, list) else [value]
    if any(isinstance(v, float) and not math.isfinite(v) for v in values):
        raise ValueError("a gain must be a finite number (no NaN or Infinity)")
    return value


GainValue = Annotated[
    StrictBool | StrictInt | FiniteFloat | list[FiniteFloat] | str, BeforeValidator(_finite_gain)
]
"""A gain override: a number (every joint), one per joint, a choice (``"lyapunov"``) or a
switch (``true``); its range is the controller's own (``control.gains``)."""


class SessionCreate(StrictBody):
    patient_id: Id  # bounded: a huge id overflowed SQLite's integer (schemathesis found it)
    mode: Literal["passive", "active", "assistive"] = "passive"
    exercises: list[PlanEntry] = Field(min_length=1, max_length=20)
    controller: str = "rbf-ftsmc-pp"
    gains: dict[str, GainValue] = Field(default_factory=dict, max_length=40)
    plant: PlantSpec = Field(
        default_factory=lambda: PlantSpec(
            kind="sim", host=None, port=None, stale_ms=None, patient_capability=None
        )
    )
    clock: Literal["realtime", "fast"] = "realtime"
    assistance: float = Field(0.5, ge=0.0, le=1.0)


class SessionPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    patient_id: int
    therapist_id: int
    mode: str
    exercises: list[dict[str, Any]]
    controller: str
    gains: dict[str, Any]
    plant: dict[str, Any]
    clock: str
    state: str
    fault: str | None  # what holds the session now (faulted, aborted, e-stopped), in words
    # the latest fault of its whole history, never erased by a re-arm (the timeline,
    # GET /sessions/{id}/events, has every one)
    last_fault: str | None = None
    # how far the *measured* arm got (control.progress): the share of the plan's
    # movement covered, the exercise under way, the repetitions counted in it and in all
    progress: float
    exercise_index: int
    repetition: int
    repetitions_done: int = 0
    repetitions_planned: int = 0
    end_reason: str | None = None  # why it ended short of the plan, in words
    assistance: float | None = None  # assistive: the level in force (0..1), live changes too
    # the patient's share of the movement's positive work (0..1; control.participation)
    # and the handle force they push with [N], live or as recorded
    participation: float | None = None
    effort_n: float | None = None
    resting: bool = False  # live: a rest between repetitions, the arm held at the start
    rest_left_s: float | None = None
    loop_health: dict[str, Any] | None
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    live: bool = False
    latched: bool = False  # e-stopped: only an explicit re-arm clears it
    control_pid: int | None = None  # the session's control process, while it lives
    # where STOP goes: the control runtime's own listener (app.runtime.estop), not this
    # server; POST {"token": …} as text/plain, or with an Authorization header
    estop_url: str | None = None
    # the clinician's record (PATCH /sessions/{id}): VAS 0..10, Borg CR10 0..10
    notes: str = ""
    pain_before: float | None = None
    pain_after: float | None = None
    fatigue: float | None = None
    signed_off_by: str | None = None  # the username, set by the server at the sign-off
    signed_off_by_id: int | None = None
    signed_off_at: datetime | None = None


def _runtime(request: Request) -> RuntimeManager:
    rt = request.app.state.runtime
    if not isinstance(rt, RuntimeManager):
        raise HTTPException(503, tr("the control runtime is not configured on this server"))
    return rt


RuntimeDep = Annotated[RuntimeManager, Depends(_runtime)]


def owned_session(session_id: IdPath, user: CurrentUser, db: SessionDep) -> TherapySession:
    row = db.get(TherapySession, session_id)
    if row is None or (user.role != "admin" and row.therapist_id != user.id):
        raise HTTPException(404, tr("session {id} not found", id=session_id))
    return row


OwnedSession = Annotated[TherapySession, Depends(owned_session)]


def _public(row: TherapySession, rt: RuntimeManager | None) -> SessionPublic:
    out = SessionPublic.model_validate(row)
    out.repetitions_planned = sum(int(x.get("repetitions", 1)) for x in row.exercises)
    out.end_reason = (row.metrics or {}).get("end_reason")
    out.participation = (row.metrics or {}).get("participation")
    if row.mode == "assistive":
        level = (row.loop_health or {}).get("assistance")
        out.assistance = float(level) if isinstance(level, int | float) else None
    out.latched = bool((row.loop_health or {}).get("latched", False))  # the last one known
    out.last_fault = row.fault
    if row.state not in ("faulted", "aborted") and not out.latched:
        out.fault = None  # re-armed since: the fault is history (last_fault, the timeline)
    if rt is not None:
        out.estop_url = rt.estop_url(row.id)
    known = rt.get(row.id) if rt is not None else None
    proc = rt.live(row.id) if rt is not None else None
    if proc is None and known is not None and known.ended.is_set():
        # its process ended just now: its last status is newer than the row, which the
        # runtime's events reach a moment later (app.server.runtime_sync)
        out.state = known.state
        out.fault = known.status.get("fault", out.fault)
        out.latched = bool(known.status.get("latched", out.latched))
        out.repetitions_done = int(known.status.get("repetitions_done", out.repetitions_done))
        out.end_reason = known.status.get("end_reason", out.end_reason)
    if proc is not None:
        st = proc.status
        out.live = True
        out.control_pid = proc.pid
        out.state = proc.state
        out.fault = st.get("fault", out.fault)
        out.latched = bool(st.get("latched", False))
        out.progress = float(st.get("progress", out.progress))
        out.exercise_index = int(st.get("exercise_index", out.exercise_index))
        out.repetition = int(st.get("repetition", out.repetition))
        out.repetitions_done = int(st.get("repetitions_done", out.repetitions_done))
        out.end_reason = st.get("end_reason", out.end_reason)
        out.participation = st.get("participation", out.participation)
        out.effort_n = st.get("effort_n")
        out.resting = bool(st.get("resting", False))
        out.rest_left_s = st.get("rest_left_s")
        if isinstance(st.get("assistance"), dict):
            out.assistance = float(st["assistance"]["level"])
        if st.get("loop") is not None:
            out.loop_health = loop_health(out.loop_health, st)
    # the runtime's reasons in the reader's language (each is used only for its own text)
    reasons = [
        (proc.status if proc is not None else {}).get("fault_reason"),
        (known.status if known is not None else {}).get("fault_reason"),
        (out.loop_health or {}).get("fault_reason"),
    ]
    out.fault = fault_words(out.fault, reasons)
    out.last_fault = fault_words(out.last_fault, reasons)
    return out


def get_resolver() -> Resolver:
    """The host-name resolver of hardware targets (tests override this dependency)."""
    return system_resolver


ResolverDep = Annotated[Resolver, Depends(get_resolver)]


def checked_host(plant: dict[str, Any], settings: Settings, resolver: Resolver) -> str:
    """The checked address of a hardware plant's host (``app.runtime.targets``); 422."""
    try:
        return check_target(
            str(plant.get("host") or ""),
            plant.get("port"),
            parse_networks(settings.hardware_networks),
            resolver,
        )
    except TargetRefused as exc:
        raise HTTPException(422, tr("plant: {why}", why=exc)) from None


def _unknown(status: int, template: str, name: str, names: Iterable[str]) -> HTTPException:
    """``name`` is none of ``names``: ``template`` (``{name}``, ``{names}``) says so."""
    return HTTPException(status, tr(template, name=repr(name), names=", ".join(names)))


def _validate_gains(controller: str, gains: dict[str, Any]) -> None:
    if controller not in CONTROLLER_NAMES:
        raise _unknown(
            422,
            N_("unknown controller {name}; choose one of {names}"),
            controller,
            CONTROLLER_NAMES,
        )
    try:
        with_overrides(default_gains(controller, 7), **gains)
    except InvalidGain as exc:
        raise HTTPException(
            422, tr("invalid gains for {controller}: {why}", controller=controller, why=exc)
        ) from None


def check_plant(plant: PlantSpec, clock: str, settings: Any, resolver: Any) -> None:
    """A hardware plant's ``host`` and ``port`` are given, the clock is real time, the
    host is in the allowed networks; the simulated patient's settings are refused for
    it. 422 saying which (a session's and a teach run's plant alike)."""
    if plant.kind != "hardware":
        return
    if not plant.host or plant.port is None:
        raise HTTPException(
            422,
            tr(
                'a hardware plant needs "host" and "port" (the robot target or its '
                "emulator: exorehab emulator --port P)"
            ),
        )
    if clock != "realtime":
        raise HTTPException(422, tr('a hardware plant runs in real time: use "clock": "realtime"'))
    if plant.patient_capability is not None:
        raise HTTPException(
            422,
            tr("patient_capability is the simulated patient's: a real patient moves as they can"),
        )
    checked_host(plant.model_dump(), settings, resolver)


@router.post("", status_code=201, response_model=SessionPublic)
def create_session(
    body: SessionCreate,
    user: CurrentUser,
    db: SessionDep,
    request: Request,
    settings: SettingsDep,
    resolver: ResolverDep,
) -> SessionPublic:
    patient = db.get(Patient, body.patient_id)
    if patient is None or (user.role != "admin" and patient.therapist_id != user.id):
        raise HTTPException(404, tr("patient {id} not found", id=body.patient_id))
    check_plant(body.plant, body.clock, settings, resolver)
    _validate_gains(body.controller, body.gains)
    problems: list[str] = []
    for i, item in enumerate(body.exercises):
        entry = ex.find(db, user, item.exercise_id)
        if entry is None:
            raise HTTPException(
                422,
                tr("exercises[{i}]: unknown exercise {id}", i=i, id=repr(item.exercise_id)),
            )
        try:
            report = ex.validate_for_patient(entry, patient, item.speed, item.repetitions)
        except TrajectoryError as exc:
            raise HTTPException(422, f"exercises[{i}] ({item.exercise_id}): {exc}") from None
        problems += [f"{item.exercise_id}: {v.message}" for v in report.violations]
    if problems:
        raise HTTPException(
            422, tr("the plan does not fit this patient: {why}", why="; ".join(problems))
        )
    row = TherapySession(
        patient_id=patient.id,
        therapist_id=patient.therapist_id,
        mode=body.mode,
        exercises=[e.model_dump() for e in body.exercises],
        controller=body.controller,
        gains=dict(body.gains),
        plant=body.plant.model_dump(exclude_none=True),
        clock=body.clock,
        state="idle",
    )
    row.loop_health = {"assistance": body.assistance}
    db.add(row)
    db.flush()
    audit.record(
        db,
        user,
        "session.create",
        f"session:{row.id}",
        {
            "patient_id": patient.id,
            "controller": body.controller,
            "gains": dict(body.gains),
            "mode": body.mode,
        },
    )
    db.commit()
    rt = request.app.state.runtime
    return _public(row, rt if isinstance(rt, RuntimeManager) else None)


@router.get("", response_model=Page[SessionPublic])
def list_sessions(
    user: CurrentUser,
    db: SessionDep,
    request: Request,
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
    patient_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
) -> Page[SessionPublic]:
    q = select(TherapySession)
    if user.role != "admin":
        q = q.where(TherapySession.therapist_id == user.id)
    if patient_id is not None:
        q = q.where(TherapySession.patient_id == patient_id)
    rows = list(db.scalars(q.order_by(TherapySession.id.desc())))
    rt = request.app.state.runtime
    rtm = rt if isinstance(rt, RuntimeManager) else None
    items = [_public(r, rtm) for r in rows[offset : offset + limit]]
    return Page(items=items, total=len(rows), limit=limit, offset=offset)


@router.get("/{session_id}", response_model=SessionPublic)
def get_session(row: OwnedSession, request: Request) -> SessionPublic:
    rt = request.app.state.runtime
    return _public(row, rt if isinstance(rt, RuntimeManager) else None)


ENDED = ("completed", "stopped", "faulted", "aborted")
"""States after which a session's post-session scores and sign-off may be recorded."""
SCORE_WORDS = {
    "pain_after": N_("pain after the session"),
    "fatigue": N_("fatigue"),
    "signed_off": N_("the sign-off"),
}


@router.patch(
    "/{session_id}",
    response_model=SessionPublic,
    responses={
        404: {"description": "not found, or not yours"},
        409: {"description": "the session has not ended yet, or its record is signed off"},
    },
)
def update_session(
    body: SessionUpdate, row: OwnedSession, user: CurrentUser, db: SessionDep, request: Request
) -> SessionPublic:
    """Record notes, pain on a visual analogue scale (0..10) before and after, fatigue
    (Borg CR10, 0..10 in half steps) and sign the record off.

    ``notes`` and ``pain_before`` may be written at any time, even before the start;
    ``pain_after``, ``fatigue`` and ``signed_off: true`` once the session has ended
    (completed, stopped, faulted or aborted), 409 before. The sign-off is the signed-in
    user, now; after it, the record is final (409). Audited: ``session.record`` (the
    fields changed; the scores' old and new values, never the notes' text) and
    ``session.sign_off``."""
    rt = request.app.state.runtime
    rtm = rt if isinstance(rt, RuntimeManager) else None
    sent = body.model_dump(exclude_unset=True)
    if row.signed_off_at is not None and sent:
        raise HTTPException(
            409,
            tr(
                "session {id} was signed off by {who} at {at} (UTC): its record is final "
                "and cannot be changed",
                id=row.id,
                who=row.signed_off_by,
                at=row.signed_off_at.isoformat(timespec="minutes"),
            ),
        )
    after = [name for name in (*POST_SESSION, "signed_off") if name in sent]
    if after:
        state = _public(row, rtm).state
        if state not in ENDED:
            what = tr(" and ").join(tr(SCORE_WORDS[n]) for n in after)
            raise HTTPException(
                409,
                tr(
                    "{what} can be recorded once the session has ended; session {id} is "
                    "{state} (pain before the session and notes can be recorded now)",
                    what=what,
                    id=row.id,
                    state=words("state", state),
                ),
            )
    changed = [n for n in ("notes", *SESSION_SCORES) if n in sent and sent[n] != getattr(row, n)]
    if changed:
        scores = {
            n: {"from": getattr(row, n), "to": sent[n]} for n in changed if n in SESSION_SCORES
        }
        audit.record(
            db, user, "session.record", f"session:{row.id}", {"fields": changed, "scores": scores}
        )
        for name in changed:
            setattr(row, name, sent[name])
    if sent.get("signed_off"):
        row.signed_off_by_id = user.id
        row.signed_off_by = user.username
        row.signed_off_at = utcnow()
        audit.record(
            db,
            user,
            "session.sign_off",
            f"session:{row.id}",
            {"scores": {n: getattr(row, n) for n in SESSION_SCORES}},
        )
    db.commit()
    return _public(row, rtm)


def _spec(
    row: TherapySession,
    db: Any,
    user: User,
    rt: RuntimeManager,
    q0: Any = None,
    resolver: Resolver = system_resolver,
) -> SessionSpec:
    patient = db.get(Patient, row.patient_id)
    plant = dict(row.plant)
    if plant.get("kind") == "hardware":
        # checked again at every start (DNS may have changed since the session was made);
        # the control process and its lease get the checked address, not the name
        plant["host"] = checked_host(plant, rt.settings, resolver)
    plan = []
    for item in row.exercises:
        entry = ex.find(db, user, item["exercise_id"])
        if entry is None:
            raise HTTPException(
                409, tr("exercise {id} no longer exists", id=repr(item["exercise_id"]))
            )
        definition = dict(entry.row.definition) if entry.row is not None else None
        plan.append(
            PlanItem(
                item["exercise_id"],
                int(item["repetitions"]),
                float(item["speed"]),
                definition,
                rest_s=float(item.get("rest_s", 0.0)),
            )
        )
    return SessionSpec(
        session_id=row.id,
        mode=row.mode,
        plan=tuple(plan),
        controller=row.controller,
        gains=dict(row.gains or {}),
        plant=plant,
        clock=row.clock,
        patient=dataclasses.asdict(ex.patient_profile(patient)),
        rom_lower_deg=tuple(patient.rom_lower_deg),
        rom_upper_deg=tuple(patient.rom_upper_deg),
        q0=tuple(q0) if q0 is not None else None,
        assistance=float((row.loop_health or {}).get("assistance", 0.5)),
        max_missed_per_s=rt.settings.deadline_max_missed_per_s,
        max_gap_s=rt.settings.deadline_max_gap_ms / 1e3,
        rt_cpu=rt.rt_cpu,
        braked_linger_s=rt.settings.braked_linger_s,
        heartbeat_timeout_s=rt.settings.heartbeat_timeout_s,
    )


def _launch_spec(
    row: TherapySession, db: Any, user: User, rt: RuntimeManager, resolver: Resolver
) -> SessionSpec:
    """The spec a start or a re-arm launches when the session has no live control
    process: its plan, from where the arm was last seen (the runtime's last status,
    else the row's)."""
    if not row.exercises:  # an assessment's run (routers.assessments): no plan
        raise HTTPException(
            409, tr("this was an assessment's run, which is not restarted: start a new one")
        )
    known = rt.get(row.id)
    q = (known.status.get("q") if known is not None else None) or (row.loop_health or {}).get("q")
    return _spec(row, db, user, rt, q, resolver)


class AssistanceChange(StrictBody):
    level: FiniteFloat = Field(
        ge=0.0,
        le=1.0,
        description="0: the patient's effort alone moves the exercise on; 1: the robot "
        "keeps the nominal pace whatever the effort (control.modes.AssistiveMode)",
    )


@router.post(
    "/{session_id}/assistance",
    response_model=SessionPublic,
    responses={
        403: {"description": "not the session's therapist"},
        409: {"description": "not an assistive session, or not live (armed, running, paused)"},
    },
)
def set_assistance(
    body: AssistanceChange, row: OwnedSession, user: CurrentUser, db: SessionDep, rt: RuntimeDep
) -> SessionPublic:
    """Change an assistive session's assistance level while it is live: the control
    process uses it from its next period. Only the session's own therapist may; every
    change is audited (``session.assistance``, from and to) and is an ``assistance``
    event of the session's timeline (who, when, "50 % → 70 %"), marked on its plots."""
    if row.therapist_id != user.id:
        raise HTTPException(403, tr("only the session's own therapist changes its assistance"))
    if row.mode != "assistive":
        raise HTTPException(
            409,
            tr(
                "session {id} is {mode}: only an assistive session has an assistance level",
                id=row.id,
                mode=words("mode", row.mode),
            ),
        )
    proc = rt.live(row.id)
    if proc is None or proc.state not in ("armed", "running", "paused"):
        state = proc.state if proc is not None else row.state
        raise HTTPException(
            409,
            tr(
                "the assistance changes while the session is live; session {id} is {state}",
                id=row.id,
                state=words("state", state),
            ),
        )
    sid, who, uid = row.id, user.username, user.id
    try:
        got = rt.assistance(sid, body.level, who=who, user_id=uid)
    except SessionEnded:
        raise HTTPException(
            409, tr("session {id} has ended: its assistance no longer changes", id=sid)
        ) from None
    except Refusal as exc:
        could_not = N_("the control runtime could not change the assistance: {why}")
        raise refusal(exc, could_not) from None
    fresh = db.get(TherapySession, sid)
    if fresh is None:
        raise HTTPException(404, tr("session {id} not found", id=sid))
    fresh.loop_health = {**(fresh.loop_health or {}), "assistance": got["level"]}
    audit.record(
        db,
        user,
        "session.assistance",
        f"session:{sid}",
        {"from": got.get("from"), "to": got["level"]},
    )
    db.commit()
    out = _public(fresh, rt)
    out.assistance = float(got["level"])  # confirmed by the control process (its status
    return out  # reaches this side a moment later)


@router.post(
    "/{session_id}/{action}",
    response_model=SessionPublic,
    responses={409: {"description": "not allowed in the current state"}},
)
def act(
    row: OwnedSession,
    action: str,
    user: CurrentUser,
    db: SessionDep,
    rt: RuntimeDep,
    resolver: ResolverDep,
) -> SessionPublic:
    """One action, relayed to the control runtime, which serialises actions per session
    and makes them idempotent (concurrent starts: one control process, every answer the
    running session). The runtime's own checks win over this one (its state is fresh)."""
    if action not in ACTIONS:
        raise _unknown(404, N_("unknown action {name}; actions: {names}"), action, ACTIONS)
    proc = rt.live(row.id)
    known = rt.get(row.id)
    if proc is not None:
        state = proc.state
    elif known is not None and known.ended.is_set():
        # its process ended just now (completed, say): its last status is newer than
        # the row, which the runtime's events reach a moment later, as in _public; the
        # row's "running" let a pause through, to a 503 (found by the stateful run)
        state = known.state
    else:
        state = row.state
    if state not in ACTIONS[action]:
        raise HTTPException(409, _illegal_words(action, state, ACTIONS[action]))
    if action in ("start", "rearm") and row.signed_off_at is not None:
        # the sign-off made the record final (PATCH /sessions/{id}); stopping is
        # always allowed, running it again is a new session
        raise HTTPException(
            409,
            tr(
                "session {id} was signed off by {who} on {at} UTC: its record is final, so "
                "it is not run again; plan a new session",
                id=row.id,
                who=row.signed_off_by,
                at=f"{row.signed_off_at:%Y-%m-%d %H:%M}",
            ),
        )
    spec = None
    if action in ("start", "rearm") and proc is None:
        spec = _launch_spec(row, db, user, rt, resolver)
    audit.record(db, user, f"session.{action}", f"session:{row.id}", {"from": state})
    db.commit()
    # give the connection back while the runtime works (arming can take many seconds):
    # held, a few concurrent starts emptied the pool and stalled every other request
    # and the journal's ingest (the soak bench's measurement)
    sid, who, uid = row.id, user.username, user.id
    db.close()
    answer: dict[str, Any] = {}
    try:
        if spec is not None:
            answer = rt.launch(spec, action, state, who=who, user_id=uid)
        elif action == "estop" or proc is not None:
            try:
                answer = rt.command(sid, action, who=who, user_id=uid)  # estop: any state
            except SessionEnded:
                if action != "rearm":
                    raise
                # its braked process ended (the linger ran out) between our look and
                # the runtime's: a re-arm then starts a new one where the arm was, as
                # when the process had ended before (a loaded CI run found this 503)
                again = db.get(TherapySession, sid)
                if again is None:
                    raise HTTPException(404, tr("session {id} not found", id=sid)) from None
                spec = _launch_spec(again, db, user, rt, resolver)
                db.close()
                answer = rt.launch(spec, action, state, who=who, user_id=uid)
        else:
            raise RuntimeUnavailable("the session has no live control process")
    except Refusal as exc:
        could_not = N_("the control runtime could not {action} the session: {why}")
        raise refusal(exc, could_not, action=words("action", action)) from None
    fresh = db.get(TherapySession, sid)
    if fresh is None:  # deleted (with its patient) meanwhile
        raise HTTPException(404, tr("session {id} not found", id=sid))
    return _answered(_public(fresh, rt), answer, state)


def _answered(out: SessionPublic, answer: dict[str, Any], before: str) -> SessionPublic:
    """``out`` with the state the runtime answered the action with, where the live
    status this side holds has not heard of it yet (the runtime's status event may
    follow its answer: a loaded CI run answered a start with "armed"). Only a state from
    before the action (the one it was taken from, or "armed", a launch's own step) is
    replaced, never a later one (a short session may have completed since). The latch
    and the fault come with the state they were answered with: an e-stop answered
    "stopped", latched, before its status event said so (loaded CI run on ecef319)."""
    took = answer.get("state")
    if out.live and isinstance(took, str) and out.state in (before, "armed"):
        out.state = took
        if "latched" in answer:
            out.latched = bool(answer["latched"])
        if "fault" in answer:
            out.fault = fault_words(answer["fault"], [answer.get("fault_reason")])
    return out


@router.get("/{session_id}/metrics")
def session_metrics(row: OwnedSession, request: Request) -> dict[str, Any]:
    rt = request.app.state.runtime
    # the runtime's last status (live, or its process just ended) is newer than the row,
    # which the runtime's events reach a moment later (app.server.runtime_sync)
    proc = rt.get(row.id) if isinstance(rt, RuntimeManager) else None
    if proc is not None and not (proc.alive or proc.ended.is_set()):
        proc = None  # the runtime died under it: the row is the record
    m = (
        proc.status.get("metrics")
        if proc is not None and proc.status.get("metrics")
        else row.metrics
    )
    duration = None
    if row.started_at is not None and row.ended_at is not None:
        duration = (row.ended_at - row.started_at).total_seconds()
    return {
        "session_id": row.id,
        "state": proc.state if proc is not None else row.state,
        "control": m,
        "exercises": row.exercises,
        # counted from the measured arm (control.progress): the live status's count
        "repetitions_done": _repetitions_done(row, m),
        "repetitions_planned": sum(int(x.get("repetitions", 1)) for x in row.exercises),
        "progress": (m or {}).get("progress", row.progress),
        "end_reason": (m or {}).get("end_reason"),
        # the patient's share of the movement's positive work, 0..1 (control.participation)
        "participation": (m or {}).get("participation"),
        "exercise_index": row.exercise_index,
        "range_of_motion_deg": None
        if not m
        else {"min": m.get("rom_min_deg"), "max": m.get("rom_max_deg")},
        "duration_s": duration,
    }


def _repetitions_done(row: TherapySession, metrics: dict[str, Any] | None) -> int:
    """The repetitions counted in ``metrics`` (the live status's, or the record's)."""
    reps = (metrics or {}).get("repetitions")
    if isinstance(reps, dict) and isinstance(reps.get("total"), int):
        return int(reps["total"])
    return row.repetitions_done


CSV_UNITS = {"q": "rad", "q_ref": "rad", "e": "rad", "phi": "rad", "tau": "Nm", "s": "au"}
"""Each CSV column group's unit in its header (``q_J4_rad``); ``au``: the law's own
units (the sliding variable, eq 10), never converted."""
ANGLES = ("q", "q_ref", "e", "phi")
"""The groups ``units=deg`` converts (``q_J4_deg``)."""


@router.get(
    "/{session_id}/telemetry",
    response_class=Response,
    responses={
        200: {
            "description": "100 Hz telemetry: CSV (the default) or Parquet (format=parquet)",
            "content": {"text/csv": {}, "application/vnd.apache.parquet": {}},
        },
        503: {"description": "the control runtime is not configured on this server"},
    },
)
def session_telemetry(
    row: OwnedSession,
    request: Request,
    format: Annotated[Literal["csv", "parquet"], Query()] = "csv",
    units: Annotated[
        Literal["rad", "deg"],
        Query(description="CSV only: joint angles (q, q_ref, e, phi) in radians or degrees"),
    ] = "rad",
) -> Response:
    """The session's 100 Hz telemetry.

    **CSV**: one header line naming every column with its unit, then one row per
    sample: ``t_s`` (session time [s]), ``state``, then per joint ``k`` = 1..7 (J4 is
    the elbow): ``q_Jk_rad`` (measured), ``q_ref_Jk_rad`` (reference), ``e_Jk_rad``
    (``q − q_ref``), ``phi_Jk_rad`` (the band's half-width φ(t)), ``tau_Jk_Nm`` (the
    commanded torque [N·m]) and ``s_Jk_au`` (the law's sliding variable, in its own
    units). With ``units=deg`` the four angle groups are in degrees and named so
    (``q_J4_deg``): the same numbers times 180/π. Not-a-number samples read ``nan``.

    **Parquet** keeps the stream's short names (``t``, ``q1``, ``q_ref1``, ``e1``,
    ``phi1``, ``tau1``, ``s1``), in SI units.
    """
    rt = request.app.state.runtime
    if not isinstance(rt, RuntimeManager):
        raise HTTPException(503, tr("the control runtime is not configured on this server"))
    path = rt.telemetry_path(row.id)
    if not path.with_suffix(".json").exists():
        raise HTTPException(404, tr("session {id} has no telemetry yet", id=row.id))
    _cols, rows = read_telemetry(path)
    n = 7
    table: dict[str, Any] = {
        "t": rows[:, 0],
        "state": [STATES[int(s)] if 0 <= s < len(STATES) else "?" for s in rows[:, 1]],
    }
    heads = {"t": "t_s", "state": "state"}  # the CSV's names
    for gi, g in enumerate(GROUPS):
        block = rows[:, 2 + gi * n : 2 + (gi + 1) * n]
        for j in range(n):
            table[f"{g}{j + 1}"] = block[:, j]
            heads[f"{g}{j + 1}"] = f"{g}_J{j + 1}"
        if g == "q_ref":
            q = rows[:, 2 : 2 + n]
            for j in range(n):
                table[f"e{j + 1}"] = q[:, j] - block[:, j]
                heads[f"e{j + 1}"] = f"e_J{j + 1}"
    fname = f"session-{row.id}-telemetry"
    if format == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        buf = io.BytesIO()
        pq.write_table(pa.table(table), buf)
        return Response(
            buf.getvalue(),
            media_type="application/vnd.apache.parquet",
            headers={"Content-Disposition": f'attachment; filename="{fname}.parquet"'},
        )
    names = list(table)
    header = []
    data = []
    for k in names:
        group = heads[k].rsplit("_J", 1)[0] if "_J" in heads[k] else None
        column = table[k]
        if group is None:
            header.append(heads[k])
        elif units == "deg" and group in ANGLES:
            header.append(f"{heads[k]}_deg")
            column = np.degrees(column)
        else:
            header.append(f"{heads[k]}_{CSV_UNITS[group]}")
        data.append(column)
    out = io.StringIO()
    out.write(",".join(header) + "\n")
    for i in range(rows.shape[0]):
        out.write(
            ",".join(x[i] if isinstance(x[i], str) else repr(float(x[i])) for x in data) + "\n"
        )
    suffix = "-deg" if units == "deg" else ""
    return Response(
        out.getvalue(),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{fname}{suffix}.csv"'},
    )


async def refuse_socket(websocket: WebSocket, code: int, reason: str) -> None:
    """Accept, then close with ``code`` (no data): closing before the handshake would
    reach a browser as a bare HTTP 403, without the code."""
    offered = websocket.scope.get("subprotocols") or []
    await websocket.accept(subprotocol=offered[0] if offered else None)
    await websocket.close(code=code, reason=reason)


def _socket_session(app: Any, session_id: int, token: str, view: bool) -> tuple[int, Any]:
    with app.state.sessionmaker() as db:
        view_of = f"sessions/{session_id}" if view else None
        user = token_user(token, app.state.settings, db, view_of=view_of, app=app)
        if user is None:
            return 4401, None
        row = db.get(TherapySession, session_id) if 1 <= session_id <= MAX_ID else None
        if row is None or (user.role != "admin" and row.therapist_id != user.id):
            return 4404, None
        patient = db.get(Patient, row.patient_id)
        db.expunge(row)
        if patient is not None:
            db.expunge(patient)
        return 0, (row, patient)


async def socket_session(
    websocket: WebSocket, session_id: int, token: str, view: bool = False
) -> tuple[TherapySession, Patient | None] | None:
    """The session (and its patient, detached from the database) a WebSocket's
    ``?token=`` may see (``view``: the 3D view, which also takes the session's viewing
    token, ``app.server.security.create_view_token``); otherwise the socket is closed,
    before any data, with 4401 (a missing or invalid token, an unknown or deactivated
    user) or 4404 (no such session, or another therapist's), and ``None`` is returned."""
    code, found = await run_in_threadpool(_socket_session, websocket.app, session_id, token, view)
    if found is None:
        await refuse_socket(
            websocket, code, "login required" if code == 4401 else "session not found"
        )
        return None
    return found


@router.websocket("/{session_id}/stream")
async def stream(websocket: WebSocket, session_id: int, token: str = "") -> None:
    """Live frames at ~30 Hz: ``{state, fault, progress, loop, columns?, frames}``.

    Browsers cannot set headers on a WebSocket, so the bearer token comes as
    ``?token=``. A missing/invalid token or a session the user may not see closes
    the socket with code 4401 / 4404 before any data (:func:`socket_session`). One
    stream more than ``EXOREHAB_MAX_STREAMS_PER_USER`` for this user, or than
    ``EXOREHAB_MAX_STREAMS`` in all, closes with 4429 and the reason in words
    (``app.state.streams``, :class:`app.server.limits.Slots`). An open stream whose
    token is revoked or idle closes with 4401 (``security.guard_socket``: within 5 s).
    The session's viewing token (``POST …/view-token``) opens it too, for this session
    only: the patient screen (``static/js/pages/patient_screen.js``), a window with no
    login, reads the repetition count and the main joint from it.
    """
    from ...runtime.telemetry import frame_columns
    from ..limits import TOO_MANY
    from ..security import decode_token

    app = websocket.app
    found = await socket_session(websocket, session_id, token, view=True)
    if found is None:
        return
    try:  # the token was accepted just now: its subject keys the caps
        user = str(decode_token(token, app.state.settings).get("sub"))
    except Exception:  # expired in between
        await refuse_socket(websocket, 4401, "login required")
        return
    slots = app.state.streams
    refused = slots.take(user)
    if refused is not None:
        await refuse_socket(websocket, TOO_MANY, refused)
        return
    try:
        plan = [int(x.get("repetitions", 1)) for x in found[0].exercises]
        work = _stream(websocket, app.state.runtime, session_id, frame_columns(7), plan)
        await guard_socket(websocket, token, f"sessions/{session_id}", work)
    finally:
        slots.give_back(user)


def _frame_reader(rt: RuntimeManager) -> Read:
    """The broadcasters' one read of the runtime per tick (:data:`app.server.broadcast.Read`)."""

    def read(session_id: int, after: int) -> tuple[int, dict[str, Any], list[Row]]:
        last, frames = rt.frames_since(session_id, after)
        proc = rt.get(session_id)
        st = proc.status if proc is not None else {}
        head = {
            "state": proc.state if proc is not None else None,
            "fault": st.get("fault"),
            "progress": st.get("progress"),
            "latched": st.get("latched"),
            "loop": st.get("loop"),
            "exercise_index": st.get("exercise_index"),
            "repetition": st.get("repetition"),
        }
        return last, head, [[x if math.isfinite(x) else None for x in f] for f in frames]

    return read


async def _stream(
    websocket: WebSocket, rt: Any, session_id: int, columns: list[str], plan: list[int]
) -> None:
    """:func:`stream`'s frames, once the socket is authorised and counted: the session's
    one broadcaster (:mod:`app.server.broadcast`) reads and encodes each message once
    for all its watchers; this socket only sends them. The first message names the
    columns, the states and the plan's ``repetitions`` per exercise."""
    await websocket.accept()
    first = {"columns": columns, "state_names": list(STATES), "repetitions": plan}
    await websocket.send_json(first)
    if not isinstance(rt, RuntimeManager):
        await websocket.send_json({"state": "unavailable"})
        return
    state = websocket.app.state
    hub = getattr(state, "broadcasts", None)
    if hub is None:  # on the event loop: no other coroutine runs in between
        hub = state.broadcasts = Broadcasts(_frame_reader(rt))
    try:
        async with hub.subscribe(session_id) as sub:
            await pump(sub, websocket.send_text)
    except (WebSocketDisconnect, RuntimeError):
        return


def _illegal_words(action: str, state: str, allowed: Iterable[str]) -> str:
    """ "cannot pause a session that is completed; …" in the request's language."""
    return tr(
        "cannot {action} a session that is {state}; {action} is allowed when {states}",
        action=words("action", action),
        state=words("state", state),
        states=tr(" or ").join(words("state", s) for s in allowed),
    )


def refusal(exc: Refusal, could_not: str, **params: Any) -> HTTPException:
    """The API's answer when the control runtime refuses or fails: 409 for an action
    the session's state does not allow, or a robot another session holds (worded in
    the request's language from the refusal's facts); 503 otherwise, ``could_not``
    (an ``N_`` template with ``{why}`` and ``params``) saying what could not be done.
    The one mapping of every caller of the runtime (sessions, assessments, teach)."""
    facts = exc.facts
    if isinstance(exc, IllegalTransition):
        if {"action", "state", "allowed"} <= facts.keys():
            return HTTPException(
                409, _illegal_words(facts["action"], facts["state"], facts["allowed"])
            )
        return HTTPException(409, str(exc))
    if isinstance(exc, LeaseConflict):
        if {"target", "holder", "state"} <= facts.keys():
            text = tr(
                "the robot at {target} is in use by session {holder} ({state}); stop that "
                "session first",
                target=facts["target"],
                holder=facts["holder"],
                state=words("state", facts["state"]),
            )
            return HTTPException(409, text)
        return HTTPException(409, str(exc))
    return HTTPException(503, tr(could_not, why=exc, **params))
