"""Database tables (SQLAlchemy 2 typed declarative). The API's schemas live in ``schemas``.

Tables: ``users``, ``patients``, ``exercises``, ``sessions`` (therapy sessions; the class
is ``TherapySession`` so it never reads as an ORM session), ``session_events`` (each
session's timeline: ``SessionEvent``) and ``audit``.

- Times are timezone-aware UTC on both SQLite and PostgreSQL (``UTCDateTime``).
- Enumerated text columns carry a CHECK constraint with the valid values.
- Constraint names follow ``NAMING`` so that migrations can refer to them.
- ``audit`` is append-only: the ORM refuses to update or delete an ``AuditEntry``
  (flush and bulk statements alike, see the listeners at the end), and the migration
  adds database triggers that refuse it too.

Imports nothing from the project.
"""

from __future__ import annotations

import unicodedata
from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    BigInteger,
    CheckConstraint,
    DateTime,
    Dialect,
    Float,
    ForeignKey,
    Integer,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    event,
    false,
    true,
)
from sqlalchemy.orm import (
    DeclarativeBase,
    Mapped,
    Mapper,
    ORMExecuteState,
    Session,
    mapped_column,
    validates,
)
from sqlalchemy.types import TypeDecorator

__all__ = [
    "AFFECTED_SIDES",
    "ARM_SIDES",
    "ASSESSMENT_KINDS",
    "CLOCKS",
    "EVENT_KINDS",
    "EXERCISE_KINDS",
    "LANGUAGES",
    "MODES",
    "NAMING",
    "ROLES",
    "SESSION_STATES",
    "Assessment",
    "AuditAppendOnly",
    "AuditEntry",
    "Base",
    "Exercise",
    "Patient",
    "SessionEvent",
    "TherapySession",
    "UTCDateTime",
    "User",
    "normalise_username",
    "utcnow",
]

ROLES = ("admin", "therapist")
LANGUAGES = ("en", "fr")  # the dashboard's (static/js/i18n.js) and the server's messages
ARM_SIDES = ("right", "left")
AFFECTED_SIDES = ("left", "right", "both")
"""The side the condition affects (``Patient.affected_side``), not the arm in the robot."""
EXERCISE_KINDS = ("joint", "cartesian")
"""Joint-space waypoints, or handle positions reached by inverse kinematics."""
MODES = ("passive", "active", "assistive")
CLOCKS = ("realtime", "fast")
SESSION_STATES = (
    "idle",
    "armed",
    "running",
    "paused",
    "completed",
    "stopped",
    "faulted",
    "aborted",
)
"""``idle → armed → running ⇄ paused → completed | stopped | faulted | aborted``."""
ASSESSMENT_KINDS = ("rom-active", "rom-passive", "strength")
"""Assessments with the robot (``Assessment.kind``; ``control.assessment`` runs them)."""
STATE_EVENTS = ("start", "pause", "resume", "fault", "estop", "rearm", "stop", "complete", "abort")
EVENT_KINDS = (*STATE_EVENTS, "assistance")  # assistance: migration 0007, a live change
"""What happened to a session (``SessionEvent.kind``); the state it entered is separate
(``assistance`` changes no state: ``state`` is the one it happened in)."""

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """An aware UTC ``datetime`` in and out, whatever the backend stores."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime: give timezone-aware UTC times")
        value = value.astimezone(UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def one_of(column: str, values: tuple[str, ...]) -> CheckConstraint:
    listed = ", ".join(f"'{v}'" for v in values)
    return CheckConstraint(f"{column} IN ({listed})", name=column)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        datetime: UTCDateTime(),
        dict[str, Any]: JSON(),
        list[Any]: JSON(),
    }


def normalise_username(username: str) -> str:
    """The key that makes two usernames the same account: NFKC, then case-folded
    (``ADMIN``, ``admin`` and the full-width ``ａｄｍｉｎ`` are one name). Logins look
    users up by it and ``users.username_key`` is unique; ``app.server.security``
    re-exports it (the one definition)."""
    return unicodedata.normalize("NFKC", username).casefold()


def _username_key(context: Any) -> str:
    """``username_key``'s default in an INSERT that does not give it (Core inserts)."""
    return normalise_username(context.get_current_parameters()["username"])


class User(Base):
    """An account. ``username_key`` (:func:`normalise_username` of ``username``, kept in
    step by :meth:`_key`) is unique, so names differing only by case or width are one
    account. ``token_version`` is in every token made for the user; bumping it (sign-out,
    password change or reset, role change, deactivation, an idle timeout) refuses every
    earlier token. ``last_seen_at`` is the last authenticated request, written at most
    every minute or so (``app.server.security.Activity``). ``language`` is the one the
    user reads the dashboard in (``LANGUAGES``; ``None``: the clinic's default)."""

    __tablename__ = "users"
    __table_args__ = (
        one_of("role", ROLES),
        CheckConstraint(
            "language IS NULL OR language IN ({})".format(", ".join(f"'{v}'" for v in LANGUAGES)),
            name="language",
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    username_key: Mapped[str] = mapped_column(String(64), unique=True, default=_username_key)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))
    active: Mapped[bool] = mapped_column(default=True, server_default=true())
    token_version: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    last_seen_at: Mapped[datetime | None] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    language: Mapped[str | None] = mapped_column(String(8))  # None: the clinic's (0008)

    @validates("username")
    def _key(self, _name: str, value: str) -> str:
        self.username_key = normalise_username(value)
        return value


class Patient(Base):
    """A pseudonymous patient: a clinic's ``code``, never a name.

    ``code`` is unique per therapist (``(therapist_id, code)``, migration 0004): two
    therapists may both have a ``PB-001``, and a taken code says nothing of another
    therapist's patients. The range of motion is per joint (7 values, degrees), inside
    the device limits.
    """

    __tablename__ = "patients"
    __table_args__ = (
        one_of("arm_side", ARM_SIDES),
        one_of("affected_side", AFFECTED_SIDES),  # NULL passes: not recorded
        CheckConstraint("mas_level BETWEEN 0 AND 4", name="mas_level"),
        UniqueConstraint("therapist_id", "code", name="uq_patients_therapist_id_code"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(32))
    height_m: Mapped[float] = mapped_column(Float)  # [m]
    mass_kg: Mapped[float] = mapped_column(Float)  # [kg]
    arm_side: Mapped[str] = mapped_column(String(8))
    upper_arm_m: Mapped[float | None] = mapped_column(Float)  # [m]
    forearm_m: Mapped[float | None] = mapped_column(Float)  # [m]
    rom_lower_deg: Mapped[list[Any]] = mapped_column()  # (7,) [deg]
    rom_upper_deg: Mapped[list[Any]] = mapped_column()  # (7,) [deg]
    mas_level: Mapped[int] = mapped_column(Integer)  # Modified Ashworth Scale 0..4
    notes: Mapped[str] = mapped_column(Text, default="", server_default="")
    diagnosis: Mapped[str] = mapped_column(String(200), default="", server_default="")
    affected_side: Mapped[str | None] = mapped_column(String(8))
    therapist_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class Exercise(Base):
    """A built-in exercise of the library (no owner) or a therapist's custom one.

    ``definition`` holds the waypoints, e.g. ``{"t": [s...], "q_deg": [[7 values]...]}``
    for ``kind="joint"``; its exact format belongs to the exercises API.
    """

    __tablename__ = "exercises"
    __table_args__ = (one_of("kind", EXERCISE_KINDS),)

    id: Mapped[int] = mapped_column(primary_key=True)
    slug: Mapped[str] = mapped_column(String(64), unique=True)
    name: Mapped[str] = mapped_column(String(128))
    kind: Mapped[str] = mapped_column(String(16))
    builtin: Mapped[bool] = mapped_column(default=False, server_default=false())
    description: Mapped[str] = mapped_column(Text, default="", server_default="")
    definition: Mapped[dict[str, Any]] = mapped_column()
    owner_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), index=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class TherapySession(Base):
    """One therapy session: its plan, its configuration, and where it got to.

    - ``exercises``: the plan, ``[{"exercise_id", "repetitions", "speed"}...]``;
    - ``gains``: overrides of the controller's defaults; ``plant``: ``{"kind": "sim"}``
      or ``{"kind": "hardware", "host", "port"}``;
    - progress: ``exercise_index`` and ``repetition`` (0-based) and ``progress``
      (0..1 of the whole plan); ``loop_health``: the runtime's last snapshot
      (lateness, deadline misses), kept for after a crash;
    - results: ``metrics`` (control metrics, when ended) and ``telemetry_path``, a file
      relative to the data directory (telemetry is never stored row per sample);
    - the clinician's record (migration 0005): ``notes``, pain on a visual analogue
      scale before and after (``pain_before``/``pain_after``, 0..10), fatigue on Borg's
      CR10 (``fatigue``, 0..10 in half steps) and the therapist's sign-off
      (``signed_off_by``: the username then, ``signed_off_by_id``, ``signed_off_at``),
      after which the record is final.
    """

    __tablename__ = "sessions"
    __table_args__ = (
        one_of("mode", MODES),
        one_of("clock", CLOCKS),
        one_of("state", SESSION_STATES),
        CheckConstraint("pain_before BETWEEN 0 AND 10", name="pain_before"),
        CheckConstraint("pain_after BETWEEN 0 AND 10", name="pain_after"),
        CheckConstraint("fatigue BETWEEN 0 AND 10", name="fatigue"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id"), index=True)
    therapist_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    mode: Mapped[str] = mapped_column(String(16))
    exercises: Mapped[list[Any]] = mapped_column()
    controller: Mapped[str] = mapped_column(String(64))
    gains: Mapped[dict[str, Any]] = mapped_column(default=dict)
    plant: Mapped[dict[str, Any]] = mapped_column()
    clock: Mapped[str] = mapped_column(String(16))
    state: Mapped[str] = mapped_column(String(16), default="idle", index=True)
    fault: Mapped[str | None] = mapped_column(Text)
    exercise_index: Mapped[int] = mapped_column(default=0, server_default="0")
    repetition: Mapped[int] = mapped_column(default=0, server_default="0")
    progress: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")
    loop_health: Mapped[dict[str, Any] | None] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column()
    ended_at: Mapped[datetime | None] = mapped_column()
    metrics: Mapped[dict[str, Any] | None] = mapped_column()
    telemetry_path: Mapped[str | None] = mapped_column(String(512))
    notes: Mapped[str] = mapped_column(Text, default="", server_default="")
    pain_before: Mapped[float | None] = mapped_column(Float)  # VAS 0..10
    pain_after: Mapped[float | None] = mapped_column(Float)  # VAS 0..10
    fatigue: Mapped[float | None] = mapped_column(Float)  # Borg CR10 0..10
    signed_off_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"))
    signed_off_by: Mapped[str | None] = mapped_column(String(64))  # the username then
    signed_off_at: Mapped[datetime | None] = mapped_column()

    @property
    def repetitions_done(self) -> int:
        """The repetitions the *measured* arm did (the runtime counts them,
        ``control.progress``; kept in ``metrics["repetitions"]``). A session recorded
        before they were counted so has only its clock-based count."""
        reps = (self.metrics or {}).get("repetitions")
        if isinstance(reps, dict) and isinstance(reps.get("total"), int):
            return int(reps["total"])
        return self.repetition + 1 if self.state == "completed" else self.repetition


class SessionEvent(Base):
    """One event of a session's timeline: what happened, the state it led to, and why.

    The timeline is the session's whole history: a re-arm adds an event, it never
    erases the fault before it (the ``sessions`` row keeps only the latest outcome).
    Most events come from the runtime's journal (``events.ingest``): ``seq`` is the
    journal's sequence number, unique, so ingesting an entry twice adds nothing.
    Events the web side records itself (``events.record``, e.g. the start-up recovery
    that aborts sessions a crash left live) have no ``seq``.

    - ``at``: when it happened (UTC); ``session_t``: the session's clock then [s]
      (``None`` before the loop ran, or for web-side events);
    - ``reason``: plain words (the fault's message), ``who``: the username, if a person
      did it.
    """

    __tablename__ = "session_events"
    __table_args__ = (
        one_of("kind", EVENT_KINDS),
        one_of("state", SESSION_STATES),
        one_of("from_state", SESSION_STATES),  # NULL passes: not every event has one
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    seq: Mapped[int | None] = mapped_column(BigInteger, unique=True)
    at: Mapped[datetime] = mapped_column(default=utcnow)
    kind: Mapped[str] = mapped_column(String(16))
    state: Mapped[str] = mapped_column(String(16))
    from_state: Mapped[str | None] = mapped_column(String(16))
    reason: Mapped[str | None] = mapped_column(Text)
    who: Mapped[str | None] = mapped_column(String(64))
    session_t: Mapped[float | None] = mapped_column(Float)  # [s]


class Assessment(Base):
    """An assessment with the robot: a guided protocol run as a session of its own
    (``session_id``; the runtime's mode ``assessment``), its results and the range of
    motion it proposes, and whether the therapist accepted it (migration 0006).

    - ``joints``: the assessed joints, 1-based (J1..J7);
    - ``results``: per joint, what was measured (``{"lower_deg": [7], "upper_deg":
      [7]}``, ``None`` where not assessed), once the run ended;
    - ``proposed_*_deg``: the patient's range of motion as the assessment proposes it
      (7 values each; the joints not assessed keep the patient's values);
    - ``accepted_*_deg``, ``accepted_by``, ``accepted_at``: what the therapist accepted
      (the proposal, or their edit of it), written into the patient's range (audited).
    """

    __tablename__ = "assessments"
    __table_args__ = (one_of("kind", ASSESSMENT_KINDS),)

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id"), index=True)
    therapist_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    session_id: Mapped[int | None] = mapped_column(ForeignKey("sessions.id"), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    joints: Mapped[list[Any]] = mapped_column()
    results: Mapped[dict[str, Any] | None] = mapped_column()
    proposed_lower_deg: Mapped[list[Any] | None] = mapped_column()  # (7,) [deg]
    proposed_upper_deg: Mapped[list[Any] | None] = mapped_column()
    accepted_lower_deg: Mapped[list[Any] | None] = mapped_column()
    accepted_upper_deg: Mapped[list[Any] | None] = mapped_column()
    accepted_by: Mapped[int | None] = mapped_column(ForeignKey("users.id"))
    accepted_at: Mapped[datetime | None] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class AuditEntry(Base):
    """Who did what, and when. Rows are only ever added (``audit.record``)."""

    __tablename__ = "audit"

    id: Mapped[int] = mapped_column(primary_key=True)
    t: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), index=True)
    action: Mapped[str] = mapped_column(String(64), index=True)
    target: Mapped[str | None] = mapped_column(String(128))
    detail: Mapped[dict[str, Any] | None] = mapped_column()


class AuditAppendOnly(RuntimeError):
    """Something tried to change or remove an audit entry."""


@event.listens_for(AuditEntry, "before_update")
def _refuse_audit_update(_mapper: Mapper[Any], _conn: Any, target: AuditEntry) -> None:
    raise AuditAppendOnly(f"audit entry {target.id} cannot be changed: the audit is append-only")


@event.listens_for(AuditEntry, "before_delete")
def _refuse_audit_delete(_mapper: Mapper[Any], _conn: Any, target: AuditEntry) -> None:
    raise AuditAppendOnly(f"audit entry {target.id} cannot be deleted: the audit is append-only")


@event.listens_for(Session, "do_orm_execute")
def _refuse_audit_bulk(state: ORMExecuteState) -> None:
    """Bulk ``update(AuditEntry)`` / ``delete(AuditEntry)`` bypass the mapper events."""
    if (state.is_update or state.is_delete) and any(
        m.class_ is AuditEntry for m in state.all_mappers
    ):
        raise AuditAppendOnly("bulk UPDATE/DELETE of the audit is refused: it is append-only")
