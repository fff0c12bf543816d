"""The API's pydantic schemas, separate from the tables (``models``).

``*Create`` is what a client sends to make a thing, ``*Update`` a partial change (only
the fields sent are applied), ``*Public`` what the API returns.

Text inputs refuse NUL characters and unpaired surrogates, which no database column
can store; numbers must be finite.

Request bodies are **strict** (:class:`StrictBody`): a boolean is not a number, a
string is not a number (``"2"`` for an integer is a 422), an integer field takes no
``2.0``, and no number is NaN or infinite (``Infinity`` parses as JSON in Python's
reader, so it is refused here, at the edge, and never reaches a JSON column). Numbers in
query strings and paths are plain ASCII decimals (:data:`DECIMAL`, :data:`INTEGER`: no
``1_0``, no other scripts' digits), the same grammar as the exercises' CSV files.

Physical ranges are not repeated here: they are checked by ``validation`` against the
plant's own limits (one source of truth), and errors name the field.

Imports nothing from the project.
"""

from __future__ import annotations

import re
from datetime import date, datetime
from typing import Annotated, Any, Generic, Literal, TypeVar

from fastapi import Path, Query
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    FiniteFloat,
    StrictInt,
    StringConstraints,
    model_validator,
)

from .i18n import N_, fmt, tr

__all__ = [
    "DECIMAL",
    "INTEGER",
    "MAX_ID",
    "POST_SESSION",
    "SESSION_SCORES",
    "AuditPublic",
    "Code",
    "IdPath",
    "Language",
    "LimitQuery",
    "MyUpdate",
    "OffsetQuery",
    "Page",
    "PatientCreate",
    "PatientPublic",
    "PatientSort",
    "PatientUpdate",
    "Progress",
    "ProgressExercise",
    "ProgressSession",
    "Readiness",
    "Role",
    "SearchQuery",
    "SessionUpdate",
    "StrictBody",
    "Token",
    "UserCreate",
    "UserPublic",
    "UserUpdate",
    "clean_text",
    "plain_number",
]

MAX_ID = 2**31 - 1
"""Ids are 32-bit on PostgreSQL: a larger one can only be 'not found', never a query."""
MAX_PAGE = 500


def clean_text(value: str) -> str:
    if "\x00" in value:
        raise ValueError(tr("text must not contain NUL characters"))
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(tr("text must be valid Unicode (no unpaired surrogates)")) from None
    return value


Text = Annotated[str, AfterValidator(clean_text)]
DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
"""A plain decimal number in text: ASCII digits only (no NaN, infinity, ``_`` or other
scripts' digits, which Python's ``float()`` would take)."""
INTEGER = re.compile(r"[+-]?[0-9]+")
"""A plain integer in text: ASCII digits only."""


def plain_number(pattern: re.Pattern[str], what: str) -> BeforeValidator:
    """Refuse a text that is not a plain ASCII ``what`` before pydantic's lax parse."""

    def check(value: Any) -> Any:
        if isinstance(value, str) and not pattern.fullmatch(value):
            raise ValueError(tr("must be {what} written with the digits 0-9", what=tr(what)))
        return value

    return BeforeValidator(check)


_ASCII_INT = plain_number(INTEGER, N_("an integer"))


class StrictBody(BaseModel):
    """The base of every request body: strict types, finite numbers, no unknown fields."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


Role = Literal["admin", "therapist"]
Language = Literal["en", "fr"]  # models.LANGUAGES
Username = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.@-]{2,63}$")]
Code = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]{1,31}$")]
"""A pseudonymous patient code (letters, digits, ``_``, ``-``): never a name."""
Password = Annotated[str, Field(min_length=1, max_length=1024), AfterValidator(clean_text)]
Id = Annotated[int, Field(ge=1, le=MAX_ID)]
IdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="the record's id"), _ASCII_INT]
LimitQuery = Annotated[int, Query(ge=1, le=MAX_PAGE, description="page size"), _ASCII_INT]
OffsetQuery = Annotated[int, Query(ge=0, le=10**9, description="rows to skip"), _ASCII_INT]
Notes = Annotated[str, Field(max_length=4000), AfterValidator(clean_text)]
Diagnosis = Annotated[str, Field(max_length=200), AfterValidator(clean_text)]
AffectedSide = Literal["left", "right", "both"]
"""The side the condition affects (``arm_side`` is the arm in the robot)."""
Degrees = list[FiniteFloat]

T = TypeVar("T")


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int


class Token(BaseModel):
    access_token: str
    token_type: Literal["bearer"] = "bearer"


# -- users ---------------------------------------------------------------------------


class UserCreate(StrictBody):
    username: Username
    password: Password
    role: Role = "therapist"
    language: Language | None = None  # None: the clinic's (GET /clinic "language")


class UserUpdate(StrictBody):
    """An admin's change to an account (``language`` may be set to ``null``: the
    clinic's default again)."""

    role: Role | None = None
    active: bool | None = None
    password: Password | None = None
    language: Language | None = None

    @model_validator(mode="after")
    def _no_nulls(self) -> UserUpdate:
        _refuse_nulls(self, self.model_fields_set - {"language"})
        return self


class UserPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    username: str
    role: Role
    active: bool
    created_at: datetime
    language: Language | None = None  # None: the clinic's default


class MyUpdate(StrictBody):
    """What a user changes of their own account (``PATCH /users/me``)."""

    language: Language | None  # null: the clinic's default


# -- patients ------------------------------------------------------------------------

PATIENT_OPTIONAL = {"upper_arm_m", "forearm_m", "affected_side"}
"""Fields a PATCH may set to ``null`` (a segment length is then derived from height; an
affected side is then not recorded)."""


class PatientCreate(StrictBody):
    """A new patient. Lengths [m], mass [kg], range of motion per joint [deg] (7 values).

    Without ``rom_lower_deg`` / ``rom_upper_deg`` the range is the device's own.
    ``therapist_id`` (admins only) gives the patient to a therapist; by default the
    patient belongs to whoever creates it.
    """

    code: Code
    height_m: FiniteFloat
    mass_kg: FiniteFloat
    arm_side: Literal["right", "left"]
    upper_arm_m: FiniteFloat | None = None
    forearm_m: FiniteFloat | None = None
    rom_lower_deg: Degrees | None = None
    rom_upper_deg: Degrees | None = None
    mas_level: StrictInt = Field(description="Modified Ashworth Scale, 0..4 (1+ rounds up)")
    notes: Notes = ""
    diagnosis: Diagnosis = Field("", description="Free text, searched with the code (q=)")
    affected_side: AffectedSide | None = Field(None, description="null: not recorded")
    therapist_id: Id | None = None


class PatientUpdate(StrictBody):
    """A partial change: only the fields sent are changed, then the whole is revalidated."""

    code: Code | None = None
    height_m: FiniteFloat | None = None
    mass_kg: FiniteFloat | None = None
    arm_side: Literal["right", "left"] | None = None
    upper_arm_m: FiniteFloat | None = None
    forearm_m: FiniteFloat | None = None
    rom_lower_deg: Degrees | None = None
    rom_upper_deg: Degrees | None = None
    mas_level: StrictInt | None = None
    notes: Notes | None = None
    diagnosis: Diagnosis | None = None
    affected_side: AffectedSide | None = None
    therapist_id: Id | None = None

    @model_validator(mode="after")
    def _no_nulls(self) -> PatientUpdate:
        _refuse_nulls(self, self.model_fields_set - PATIENT_OPTIONAL)
        return self


class PatientPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    code: str
    height_m: float
    mass_kg: float
    arm_side: str
    upper_arm_m: float | None
    forearm_m: float | None
    rom_lower_deg: list[float]
    rom_upper_deg: list[float]
    mas_level: int
    notes: str
    diagnosis: str
    affected_side: str | None
    therapist_id: int
    created_at: datetime
    updated_at: datetime
    last_session_at: datetime | None = None  # when the most recent session started (UTC)


# -- a course of therapy: a session's clinical record, a patient's progress ---------

PatientSort = Literal["code", "-code", "last_session", "-last_session", "created", "-created"]
"""``GET /patients?sort=``: by code, by the last session's start, or by creation; a
leading ``-`` is descending. Patients without a session come last either way."""
SearchQuery = Annotated[
    str,
    Query(max_length=100, description="part of the code or of the diagnosis, any case"),
    AfterValidator(clean_text),
]


def _borg_cr10(value: float | None) -> float | None:
    if value is not None and value * 2 != round(value * 2):
        raise ValueError(
            tr(
                "{value} is not on Borg's CR10 scale: give 0 to 10 in steps of 0.5 "
                "(e.g. 0.5, 3 or 7.5)",
                value=fmt(value),
            )
        )
    return value


Vas = Annotated[
    FiniteFloat,
    Field(ge=0.0, le=10.0, description="visual analogue scale: 0 no pain .. 10 worst pain"),
]
BorgCR10 = Annotated[
    FiniteFloat,
    Field(ge=0.0, le=10.0, description="Borg CR10: 0 nothing at all .. 10 extremely strong"),
]
SESSION_SCORES = ("pain_before", "pain_after", "fatigue")
POST_SESSION = ("pain_after", "fatigue")
"""Scores that describe the session once it is over: only after it has ended."""


class SessionUpdate(StrictBody):
    """The clinician's record of a session (``PATCH /sessions/{id}``): only the fields
    sent change; a score may be ``null`` (cleared) until the sign-off.

    - ``notes`` and ``pain_before`` at any time; ``pain_after``, ``fatigue`` and the
      sign-off once the session has ended (409 before).
    - ``signed_off: true`` signs the record off as the signed-in user, now (the server
      sets who and when); after it nothing here changes any more (409).
    """

    notes: Notes | None = None
    pain_before: Vas | None = None
    pain_after: Vas | None = None
    fatigue: Annotated[BorgCR10 | None, AfterValidator(_borg_cr10)] = None
    signed_off: Literal[True] | None = Field(
        None, description="true: sign the record off (final); it cannot be undone"
    )

    @model_validator(mode="after")
    def _no_nulls(self) -> SessionUpdate:
        _refuse_nulls(self, self.model_fields_set & {"notes", "signed_off"})
        return self


class ProgressExercise(BaseModel):
    exercise_id: str
    name: str  # the exercise's name, or its id when it no longer exists
    repetitions: int
    speed: float


class ProgressSession(BaseModel):
    """One session of the course: when, what, how far each joint went, how well it
    tracked, and the clinician's scores. Per-joint lists are ``(7,)``, degrees."""

    session_id: int
    date: str  # the day it started, in the clinic's time zone (YYYY-MM-DD)
    started_at: datetime
    ended_at: datetime | None
    state: str
    mode: str
    assistance: float | None  # 0..1, the assistive mode's level last set (live changes too)
    controller: str
    exercises: list[ProgressExercise]
    duration_s: float | None
    repetitions_done: int
    rom_min_deg: list[float] | None
    rom_max_deg: list[float] | None
    rom_range_deg: list[float] | None  # max − min per joint
    tracking_error_rms_deg: list[float] | None
    tracking_error_max_deg: list[float] | None
    participation: float | None  # 0..1 when the runtime measured it
    pain_before: float | None
    pain_after: float | None
    fatigue: float | None
    notes: str
    signed_off_by: str | None
    signed_off_at: datetime | None


class Progress(BaseModel):
    patient_id: int
    code: str
    time_zone: str  # the clinic's (EXOREHAB_CLINIC_TZ): ``date`` and from/to are its days
    date_from: date | None
    date_to: date | None
    sessions: list[ProgressSession]


# -- audit and health ----------------------------------------------------------------


class AuditPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    t: datetime
    user_id: int | None
    action: str
    target: str | None
    detail: dict[str, Any] | None


class Readiness(BaseModel):
    ready: bool
    database: str
    migrations: str
    runtime: str


def _refuse_nulls(model: BaseModel, fields: set[str]) -> None:
    nulls = sorted(f for f in fields if getattr(model, f) is None)
    if nulls:
        raise ValueError(
            tr("{fields} cannot be null: leave the field out to keep it", fields=", ".join(nulls))
        )
