"""Exercises: the built-in library, custom waypoint trajectories, and their safety checks.

The service behind ``routers.exercises``; the sessions part builds its references with
:func:`find` + :func:`session_trajectory` and the patient helpers below.

**Built-ins** are served from code (``control.trajectories.EXERCISES``), never stored:
the library is the one source of truth, nothing about them is per user, and their id
is the library's (``elbow-flexion``), stable across restarts and databases. The
clinical library is the exercises for the device's 7 joints; the seed paper's 2-DoF
``seed-2dof-steps`` (for the planar two-link arm) is left out of it (``GET`` answers
404 saying why).

**Custom exercises** are rows of ``exercises`` (``kind="joint"``, ``builtin=False``,
an owner) with id ``custom-`` + 12 random hex digits, so an id is never reused after a
deletion (a session's plan refers to exercises by id). ``definition`` holds::

    {"version": 1, "space": "joint", "bc": "clamped" | "natural",
     "units": "rad" | "deg", "t": [s, ...], "q": [[7 values], ...],   # as given
     "source": "json" | "csv", "figures": {...}}                      # at speed 1

The reference is ``CubicSpline(t, radians(q), bc)`` (C²; ``clamped`` starts and ends
at rest). Before anything is stored, the waypoints are checked (:func:`check_custom`):
at least 2, at most :data:`MAX_WAYPOINTS`, times finite and strictly increasing from
0, at most :data:`MAX_DURATION_S`, 7 finite positions each inside the device's
position limits; then the spline itself against the device (:func:`device_check_limits`):
position, velocity, acceleration (:data:`DEVICE_ACCELERATION`, the same cap every
patient's range of motion defaults to, so a custom exercise that passes here is not
refused on acceleration for every patient) and the torque of the robot alone by
inverse dynamics. Every problem is an ``InputInvalid`` (422) naming the joint, the
limit and the time (or the waypoint, or the CSV line).

**CSV** (:func:`parse_csv`): UTF-8 text (a BOM is fine), comma-separated, one header
line ``t,q1,q2,q3,q4,q5,q6,q7`` (case and spaces ignored), then one waypoint per line:
the time [s] and the 7 joint positions, in the units given with the upload. Blank
lines and lines starting with ``#`` are skipped; numbers are plain decimals
(``-1.5``, ``2e-3``; no NaN, no infinity, no thousands separators, ASCII digits 0-9
only: ``schemas.DECIMAL``, the grammar of numbers in query strings too). Errors name the
line (1-based, counting every line of the file).

**Per-patient check** (:func:`validate_for_patient`): the exercise for the device
fitted to the patient (``plant.load_robot(DEVICE, profile)``; it matters for the
Cartesian square, whose joints come from inverse kinematics), at ``speed`` and
``repetitions``, against ``Limits.for_patient`` (their range of motion, the device's
speed limits less the plan's headroom, ``app.runtime.plan.reference_speed_limit``: the
same cap as the device check of a custom exercise, :data:`DEVICE_ACCELERATION`) and
the torque predicted with the
patient's arm (``patient_model``). Repetitions of a closed cycle are identical, so one
cycle is checked (after checking that the cycle is closed, which repeating needs), on
the time grid of the exercise's own clock (step :data:`VALIDATION_DT` at speed 1), so
slowing an exercise down does not multiply the work.

Robots are loaded per call: a Pinocchio model's ``data`` is not safe to share between
the request threads. Only immutable results (the built-ins' figures) are cached.

**Off the web process:** the two heavy checks (the spline against the device in
:func:`check_custom`, and :func:`validate_for_patient`) run through
:func:`app.server.workers.run`, in a worker process (``_device_report``,
``_patient_report``: module-level functions of plain data), so that their held GIL
(about 1–1.5 ms per second of exercise) is not the event loop's.
"""

from __future__ import annotations

import itertools
import math
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from sqlalchemy import Text, cast, false, func, select
from sqlalchemy.orm import Session

from control.references import (
    DEFAULT_PATIENT_ACCELERATION,
    Limits,
    LimitViolation,
    ValidationReport,
    patient_model,
    validate_reference,
)
from control.smoothing import fit_into_limits
from control.trajectories import (
    EXERCISES,
    CubicSpline,
    ExerciseSpec,
    Repeated,
    Trajectory,
    TrajectoryError,
    make_exercise,
)
from plant import PatientProfile, Robot, load_robot

from ..runtime.plan import (
    REFERENCE_SPEED_FRACTION,
    reference_speed_limit,
    repeat_and_scale,
    spline_of,
)
from . import i18n, lang_fr, workers
from .i18n import fmt, tr
from .models import Exercise, Patient, TherapySession, User
from .schemas import DECIMAL
from .schemas_exercises import (
    MAX_REPETITIONS,
    MAX_SPEED,
    MAX_WAYPOINTS,
    BoundaryCondition,
    ExerciseDetail,
    ExerciseSummary,
    ExerciseValidation,
    Preview,
    Units,
    ViolationPublic,
    Waypoint,
)
from .validation import (
    DEVICE,
    FieldError,
    InputInvalid,
    device_limits,
    joint_word,
    limit_message,
    plain_degrees,
    speed_message,
)

__all__ = [
    "CSV_COLUMNS",
    "CUSTOM_PREFIX",
    "DEVICE_ACCELERATION",
    "FIT_MARGIN_DEG",
    "MAX_CSV_BYTES",
    "MAX_DURATION_S",
    "MAX_PREVIEW_SAMPLES",
    "PREVIEW_RATE_HZ",
    "VALIDATION_DT",
    "Entry",
    "Fitted",
    "JointFit",
    "RawWaypoint",
    "builtin_specs",
    "check_custom",
    "definition",
    "detail",
    "device_check_limits",
    "find",
    "fit_for_patient",
    "fit_waypoints",
    "new_slug",
    "not_found_message",
    "parse_csv",
    "patient_limits",
    "patient_profile",
    "preview",
    "raw_waypoints",
    "session_trajectory",
    "sessions_using",
    "summary",
    "trajectory",
    "validate_for_patient",
]

MAX_DURATION_S = 600.0
"""Longest custom exercise (one repetition at speed 1) [s]."""
PREVIEW_RATE_HZ = 50.0
MAX_PREVIEW_SAMPLES = 1501
"""A preview has at most this many samples: 50 Hz up to 30 s, coarser beyond."""
VALIDATION_DT = 0.005
"""Grid step of every limit check, on the exercise's own clock [s]."""
DEVICE_ACCELERATION = DEFAULT_PATIENT_ACCELERATION
"""Per-joint acceleration cap of a custom exercise [rad/s²] (360°/s²)."""
CUSTOM_PREFIX = "custom-"
CSV_COLUMNS = ("t", "q1", "q2", "q3", "q4", "q5", "q6", "q7")
MAX_CSV_BYTES = 1 << 20
MAX_ERRORS = 20
"""At most this many problems are reported for one input (the first ones)."""
DEFINITION_VERSION = 1

Vec = npt.NDArray[np.float64]
Loc = tuple[str | int, ...]
_UNIT_TEXT = {"rad": " rad", "deg": "°"}


# ---------------------------------------------------------------------- lookup


@cache
def builtin_specs() -> dict[str, ExerciseSpec]:
    """The clinical library: the exercises for the device's joints, in library order."""
    n = device_limits().n
    return {k: spec for k, spec in EXERCISES.items() if spec.dof == n}


@dataclass(frozen=True)
class Entry:
    """An exercise the caller may see: a built-in (``spec``) or a custom one (``row``)."""

    id: str
    spec: ExerciseSpec | None = None
    row: Exercise | None = None

    @property
    def kind(self) -> Literal["builtin", "custom"]:
        return "builtin" if self.spec is not None else "custom"


def find(session: Session, user: User, exercise_id: str) -> Entry | None:
    """The exercise, if ``user`` may see it (built-ins: everyone; custom: its owner and
    admins); ``None`` otherwise, exactly as if it did not exist."""
    spec = builtin_specs().get(exercise_id)
    if spec is not None:
        return Entry(exercise_id, spec=spec)
    if not exercise_id.startswith(CUSTOM_PREFIX):
        return None
    row = session.scalars(
        select(Exercise).where(Exercise.slug == exercise_id, Exercise.builtin == false())
    ).first()
    if row is None or (user.role != "admin" and row.owner_id != user.id):
        return None
    return Entry(exercise_id, row=row)


def not_found_message(exercise_id: str) -> str:
    spec = EXERCISES.get(exercise_id)
    if spec is not None and exercise_id not in builtin_specs():
        return tr(
            "exercise {id} is for a {dof}-DoF arm, not the {n}-DoF {device}: it is not in "
            "the clinical library",
            id=repr(exercise_id),
            dof=spec.dof,
            n=device_limits().n,
            device=DEVICE,
        )
    return tr("exercise {id} not found", id=repr(exercise_id))


def new_slug() -> str:
    return CUSTOM_PREFIX + secrets.token_hex(6)


def sessions_using(session: Session, exercise_id: str) -> int:
    """How many sessions' plans name ``exercise_id`` (their ``exercises`` JSON, as text:
    ids are ``[a-z0-9-]`` only, so the quoted id cannot match anything else)."""
    pattern = f'%"{exercise_id}"%'
    query = (
        select(func.count())
        .select_from(TherapySession)
        .where(cast(TherapySession.exercises, Text).like(pattern))
    )
    return int(session.scalar(query) or 0)


# ---------------------------------------------------------------- trajectories


def _device_robot() -> Robot:
    return load_robot(DEVICE)


def trajectory(entry: Entry, robot: Robot) -> Trajectory:
    """One repetition at speed 1, for ``robot`` (the device, or the device fitted to a
    patient)."""
    if entry.spec is not None:
        return make_exercise(entry.spec.id, robot)
    assert entry.row is not None
    return spline_of(entry.row.definition)


def _check_plan(speed: float, repetitions: int) -> None:
    if not (math.isfinite(speed) and 0.0 < speed <= MAX_SPEED):
        raise TrajectoryError(
            tr("speed must be in (0, {max}], got {got}", max=fmt(MAX_SPEED), got=fmt(speed, ""))
        )
    if not 1 <= repetitions <= MAX_REPETITIONS:
        raise TrajectoryError(
            tr(
                "repetitions must be in 1..{max}, got {got}",
                max=MAX_REPETITIONS,
                got=repr(repetitions),
            )
        )


def _scaled(cycle: Trajectory, speed: float, repetitions: int) -> Trajectory:
    _check_plan(speed, repetitions)
    return repeat_and_scale(cycle, speed, repetitions)


def session_trajectory(
    entry: Entry, robot: Robot, speed: float = 1.0, repetitions: int = 1
) -> Trajectory:
    """The whole reference a session plays: ``repetitions`` cycles at ``speed``.

    Raises ``TrajectoryError`` for a bad speed or repetition count, or for repeating an
    exercise that is not a closed cycle.
    """
    return _scaled(trajectory(entry, robot), speed, repetitions)


def _repeatable(cycle: Trajectory) -> bool:
    try:
        Repeated(cycle, 2)
    except TrajectoryError:
        return False
    return True


def device_check_limits(robot: Robot) -> Limits:
    """What every exercise must respect on the device alone (no patient); its speed
    leaves the plan's headroom below the safety limit (``reference_speed_limit``)."""
    return Limits.for_patient(
        robot, velocity=reference_speed_limit(robot), acceleration=DEVICE_ACCELERATION
    )


def _rounded(v: Vec, digits: int = 6) -> list[float]:
    return [round(float(x), digits) for x in v]


def _figures(cycle: Trajectory, report: ValidationReport) -> dict[str, Any]:
    assert report.peak_torque is not None
    return {
        "duration_s": round(float(cycle.duration), 9),
        "peak_speed_rad_s": _rounded(report.peak_speed),
        "peak_acceleration_rad_s2": _rounded(report.peak_acceleration),
        "peak_torque_nm": _rounded(report.peak_torque, 4),
        "repeatable": _repeatable(cycle),
    }


@cache
def _builtin_figures(exercise_id: str) -> dict[str, Any]:
    robot = _device_robot()
    cycle = make_exercise(exercise_id, robot)
    report = validate_reference(cycle, device_check_limits(robot), robot, VALIDATION_DT)
    return _figures(cycle, report)


def builtin_words(spec: ExerciseSpec) -> tuple[str, str]:
    """A built-in's name and description in the request's language (the library's own
    words are English; ``lang_fr.WORDS["exercise"]`` and ``["exercise-description"]``
    hold the French). A custom exercise keeps the words it was saved with."""
    if i18n.current() == "fr":
        name = lang_fr.WORDS["exercise"].get(spec.id, spec.name)
        return name, lang_fr.WORDS["exercise-description"].get(spec.id, spec.description)
    return spec.name, spec.description


def summary(entry: Entry) -> ExerciseSummary:
    return ExerciseSummary(**_summary_fields(entry))


def _summary_fields(entry: Entry) -> dict[str, Any]:
    if entry.spec is not None:
        spec = entry.spec
        name, description = builtin_words(spec)
        return {
            "id": spec.id,
            "name": name,
            "description": description,
            "kind": "builtin",
            "dof": spec.dof,
            **_builtin_figures(spec.id),
            "owner_id": None,
            "created_at": None,
        }
    row = entry.row
    assert row is not None
    return {
        "id": row.slug,
        "name": row.name,
        "description": row.description,
        "kind": "custom",
        "dof": len(row.definition["q"][0]),
        **row.definition["figures"],
        "owner_id": row.owner_id,
        "created_at": row.created_at,
    }


def preview(traj: Trajectory) -> Preview:
    """``traj`` sampled at :data:`PREVIEW_RATE_HZ`, or coarser so that there are at most
    :data:`MAX_PREVIEW_SAMPLES` samples; both ends included."""
    steps = max(math.ceil(traj.duration * PREVIEW_RATE_HZ - 1e-9), 1)
    steps = min(steps, MAX_PREVIEW_SAMPLES - 1)
    ts = np.linspace(0.0, traj.duration, steps + 1)
    q = traj.evaluate(ts)[0]
    return Preview(
        dt_s=float(traj.duration / steps),
        t=_rounded(ts, 4),
        q=[_rounded(row) for row in q],
    )


@cache
def _builtin_preview(exercise_id: str) -> Preview:
    return preview(make_exercise(exercise_id, _device_robot()))


def detail(entry: Entry) -> ExerciseDetail:
    fields = _summary_fields(entry)
    if entry.row is None:
        return ExerciseDetail(
            **fields, bc=None, units=None, waypoints=None, preview=_builtin_preview(entry.id)
        )
    d = entry.row.definition
    waypoints = [Waypoint(t=t, q=q) for t, q in zip(d["t"], d["q"], strict=True)]
    return ExerciseDetail(
        **fields, bc=d["bc"], units=d["units"], waypoints=waypoints, preview=preview(spline_of(d))
    )


# ---------------------------------------------------------------- custom input


@dataclass(frozen=True)
class RawWaypoint:
    """One waypoint as received, with where it came from (for the error messages)."""

    loc: Loc  # e.g. ("waypoints", 3) or ("file", 12)
    label: str  # e.g. "waypoints[3]" or "line 12"
    t: float
    q: Sequence[float]


def raw_waypoints(waypoints: Sequence[Waypoint]) -> list[RawWaypoint]:
    """The JSON body's waypoints, located as ``waypoints[i]``."""
    return [
        RawWaypoint(("waypoints", i), f"waypoints[{i}]", w.t, w.q) for i, w in enumerate(waypoints)
    ]


class _Errors:
    def __init__(self) -> None:
        self.items: list[FieldError] = []

    def add(self, loc: Loc, msg: str, ctx: dict[str, Any] | None = None) -> None:
        if len(self.items) < MAX_ERRORS:
            self.items.append(FieldError(loc, msg, ctx=ctx))

    def raise_any(self) -> None:
        if self.items:
            raise InputInvalid(self.items)


def parse_csv(data: bytes) -> list[RawWaypoint]:
    """The waypoints of a CSV file (the format is in the module's docstring)."""
    where: Loc = ("file",)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        msg = tr("the file is not UTF-8 text (byte {at})", at=e.start)
        raise InputInvalid([FieldError(where, msg)]) from None
    errors = _Errors()
    header_seen = False
    out: list[RawWaypoint] = []
    for lineno, line in enumerate(text.split("\n"), start=1):
        line = line.rstrip("\r")
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        loc: Loc = ("file", lineno)
        if not header_seen:
            header_seen = True
            if [c.lower() for c in cells] != list(CSV_COLUMNS):
                errors.add(
                    loc,
                    tr(
                        "line {n}: the header must be {header} (time [s], then joints J1..J7)",
                        n=lineno,
                        header=",".join(CSV_COLUMNS),
                    ),
                )
                break
            continue
        if len(out) >= MAX_WAYPOINTS:
            errors.add(loc, tr("line {n}: more than {max} waypoints", n=lineno, max=MAX_WAYPOINTS))
            break
        if len(cells) != len(CSV_COLUMNS):
            errors.add(
                loc,
                tr(
                    "line {n}: expected {count} values (t, q1..q7), got {got}",
                    n=lineno,
                    count=len(CSV_COLUMNS),
                    got=len(cells),
                ),
            )
            continue
        bad = [name for name, c in zip(CSV_COLUMNS, cells, strict=True) if not DECIMAL.fullmatch(c)]
        if bad:
            errors.add(
                loc,
                tr("line {n}: {names} not a finite decimal number", n=lineno, names=", ".join(bad)),
            )
            continue
        values = [float(c) for c in cells]
        if not all(math.isfinite(v) for v in values):  # e.g. 1e999
            errors.add(loc, tr("line {n}: a value is too large", n=lineno))
            continue
        out.append(RawWaypoint(loc, tr("line {n}", n=lineno), values[0], values[1:]))
    if not header_seen:
        errors.add(
            where,
            tr("the file is empty: expected the header {header}", header=",".join(CSV_COLUMNS)),
        )
    errors.raise_any()
    return out


def check_custom(
    raw: Sequence[RawWaypoint], units: Units, bc: BoundaryCondition, where: Loc
) -> tuple[CubicSpline, ValidationReport]:
    """The spline through ``raw``, checked against the device; ``InputInvalid`` (every
    problem found, up to :data:`MAX_ERRORS`) otherwise. ``where`` locates problems of
    the whole (``("waypoints",)`` or ``("file",)``)."""
    lim = device_limits()
    n = lim.n
    errors = _Errors()
    if len(raw) < 2:
        errors.add(where, tr("at least 2 waypoints are needed, got {got}", got=len(raw)))
    if len(raw) > MAX_WAYPOINTS:
        errors.add(where, tr("at most {max} waypoints, got {got}", max=MAX_WAYPOINTS, got=len(raw)))
    errors.raise_any()
    for w in raw:
        if len(w.q) != n:
            errors.add(
                w.loc,
                tr(
                    "{where}: expected {n} joint positions (J1..J{n}), got {got}",
                    where=w.label,
                    n=n,
                    got=len(w.q),
                ),
            )
        if not math.isfinite(w.t):
            errors.add(w.loc, tr("{where}: t is not a finite number", where=w.label))
        for j, v in enumerate(w.q):
            if not math.isfinite(v):
                errors.add(
                    w.loc, tr("{where}: J{j} is not a finite number", where=w.label, j=j + 1)
                )
    errors.raise_any()
    if raw[0].t != 0.0:
        errors.add(
            raw[0].loc, tr("{where}: the first waypoint must be at t = 0 s", where=raw[0].label)
        )
    for prev, w in itertools.pairwise(raw):
        if not w.t > prev.t:
            errors.add(
                w.loc,
                tr(
                    "{where}: t = {t} s does not come after the previous waypoint's "
                    "t = {before} s (times must increase strictly)",
                    where=w.label,
                    t=fmt(w.t),
                    before=fmt(prev.t),
                ),
            )
    if raw[-1].t > MAX_DURATION_S:
        errors.add(
            raw[-1].loc,
            tr(
                "{where}: the exercise would last {t} s; at most {max} s",
                where=raw[-1].label,
                t=fmt(raw[-1].t),
                max=fmt(MAX_DURATION_S),
            ),
        )
    errors.raise_any()
    lower = np.asarray(lim.lower_deg if units == "deg" else np.radians(lim.lower_deg))
    upper = np.asarray(lim.upper_deg if units == "deg" else np.radians(lim.upper_deg))
    u = _UNIT_TEXT[units]
    for w in raw:
        for j, v in enumerate(w.q):
            bound = upper[j] if v > upper[j] + 1e-9 else lower[j] if v < lower[j] - 1e-9 else None
            if bound is None:
                continue
            said, edge = fmt(v) + u, fmt(bound, ".6g") + u
            if units == "rad":  # and in degrees, as a person reads an angle
                said += f" ({plain_degrees(math.degrees(v))})"
                edge += f" ({plain_degrees(math.degrees(bound))})"
            errors.add(
                w.loc,
                tr(
                    "{where} (t = {t} s): {joint}: {value} is past the device's limit of {bound}",
                    where=w.label,
                    t=fmt(w.t),
                    joint=joint_word(j + 1),
                    value=said,
                    bound=edge,
                ),
                ctx={"joint": j + 1, "value": v, "limit": float(bound), "unit": units},
            )
    errors.raise_any()
    t = np.array([w.t for w in raw])
    q = np.array([list(w.q) for w in raw], dtype=float)
    q = np.radians(q) if units == "deg" else q
    try:
        spline = CubicSpline(t, q, bc=bc)
    except TrajectoryError as e:  # pragma: no cover - everything it checks is checked above
        raise InputInvalid([FieldError(where, str(e))]) from None
    report = workers.run(_device_report, t, q, bc)  # the heavy part: off the web process
    for violation in report.violations:
        said = _message(violation, report, "device's")
        errors.add(
            where,
            tr("the spline through the waypoints breaks a device limit: {why}", why=said),
            ctx={"joint": violation.joint, "limit": violation.limit, "t": violation.t},
        )
    errors.raise_any()
    return spline, report


def _device_report(t: Vec, q: Vec, bc: BoundaryCondition) -> ValidationReport:
    """The spline through ``(t, q [rad])`` against the device (in a worker process)."""
    robot = _device_robot()
    spline = CubicSpline(t, q, bc=bc)
    return validate_reference(spline, device_check_limits(robot), robot, VALIDATION_DT)


def definition(
    raw: Sequence[RawWaypoint],
    units: Units,
    bc: BoundaryCondition,
    source: Literal["json", "csv"],
    spline: CubicSpline,
    report: ValidationReport,
) -> dict[str, Any]:
    """What ``exercises.definition`` stores for a custom exercise that passed."""
    return {
        "version": DEFINITION_VERSION,
        "space": "joint",
        "bc": bc,
        "units": units,
        "t": [float(w.t) for w in raw],
        "q": [[float(v) for v in w.q] for w in raw],
        "source": source,
        "figures": _figures(spline, report),
    }


# ---------------------------------------------------------------- per patient


def patient_profile(patient: Patient) -> PatientProfile:
    return PatientProfile(
        height_m=patient.height_m,
        mass_kg=patient.mass_kg,
        arm_side=patient.arm_side,
        upper_arm_m=patient.upper_arm_m,
        forearm_m=patient.forearm_m,
        mas_level=patient.mas_level,
    )


def patient_limits(robot: Robot, patient: Patient) -> Limits:
    """The patient's range of motion (stored in degrees) inside the device's limits."""
    return _rom_limits(robot, patient.rom_lower_deg, patient.rom_upper_deg)


def _rom_limits(robot: Robot, lower_deg: Sequence[float], upper_deg: Sequence[float]) -> Limits:
    return Limits.for_patient(
        robot,
        lower=np.radians(np.asarray(lower_deg, dtype=float)),
        upper=np.radians(np.asarray(upper_deg, dtype=float)),
        velocity=reference_speed_limit(robot),  # headroom below the safety limit
    )


def validate_for_patient(
    entry: Entry, patient: Patient, speed: float = 1.0, repetitions: int = 1
) -> ExerciseValidation:
    """The exercise against ``patient``'s range of motion and predicted torque.

    Raises ``TrajectoryError`` for a bad speed or repetition count, or repeating an
    exercise that is not a closed cycle.
    """
    _check_plan(speed, repetitions)
    source: str | dict[str, Any]
    if entry.spec is not None:
        source = entry.spec.id
    else:
        assert entry.row is not None
        source = dict(entry.row.definition)
    duration, n, report = workers.run(  # the heavy part: off the web process
        _patient_report,
        source,
        patient_profile(patient),
        list(patient.rom_lower_deg),
        list(patient.rom_upper_deg),
        speed,
        repetitions,
    )
    return ExerciseValidation(
        exercise_id=entry.id,
        patient_id=patient.id,
        speed=speed,
        repetitions=repetitions,
        duration_s=round(duration, 9),
        ok=report.ok,
        violations=[_public(v, report) for v in report.violations],
        peak_speed_rad_s=_rounded(report.peak_speed),
        peak_acceleration_rad_s2=_rounded(report.peak_acceleration),
        peak_torque_nm=_rounded(
            report.peak_torque if report.peak_torque is not None else np.zeros(n), 4
        ),
    )


def _patient_report(
    source: str | dict[str, Any],
    profile: PatientProfile,
    rom_lower_deg: list[float],
    rom_upper_deg: list[float],
    speed: float,
    repetitions: int,
) -> tuple[float, int, ValidationReport]:
    """:func:`validate_for_patient`'s work, from plain data (in a worker process):
    ``source`` is a built-in's id or a custom exercise's ``definition``. Returns the
    whole plan's duration [s], the joint count and the report of one cycle."""
    robot = load_robot(DEVICE, profile)
    cycle = make_exercise(source, robot) if isinstance(source, str) else spline_of(source)
    whole = _scaled(cycle, speed, repetitions)  # checks the plan (closure included)
    one = _scaled(cycle, speed, 1)
    dt = VALIDATION_DT / min(speed, 1.0)  # the same samples of the cycle at any speed
    limits = _rom_limits(robot, rom_lower_deg, rom_upper_deg)
    report = validate_reference(one, limits, patient_model(robot, profile), dt)
    return float(whole.duration), cycle.n, report


def _message(v: LimitViolation, report: ValidationReport, whose: str) -> str:
    """The violation in plain words (``validation.limit_message``: the joint's name,
    degrees); a speed over the plan's headroom is said with the joint's peak
    (``report``). ``whose``: "patient's" or "device's"."""
    if v.limit == "velocity" and math.isfinite(v.value) and math.isfinite(v.bound):
        peak = float(report.peak_speed[v.joint - 1])
        return speed_message(v.joint, peak, v.bound, v.bound / REFERENCE_SPEED_FRACTION, v.t)
    return limit_message(v.joint, v.limit, v.value, v.bound, v.t, whose)


def _public(v: LimitViolation, report: ValidationReport) -> ViolationPublic:
    return ViolationPublic(
        joint=v.joint,
        limit=v.limit,
        t=round(v.t, 6),
        value=v.value if math.isfinite(v.value) else None,
        bound=v.bound,
        unit=v.unit,
        message=_message(v, report, "patient's"),
    )


# ---------------------------------------------------------------- fitting to a patient

FIT_MARGIN_DEG = 1.0
"""A fitted exercise stays this far inside the patient's range of motion, per side [deg]
(the validation itself allows no margin: the fitted one has this much to spare)."""
FIT_SAMPLE_S = 0.1
"""Waypoint spacing when a built-in exercise is turned into waypoints [s]."""


@dataclass(frozen=True)
class JointFit:
    """How one joint was fitted: ``q' = centre_to + scale (q − centre_from)`` [deg]."""

    joint: int  # 1-based
    scale: float  # amplitude factor, in (0, 1]
    from_deg: tuple[float, float]  # the exercise's range on this joint
    to_deg: tuple[float, float]  # the fitted range


@dataclass(frozen=True)
class Fitted:
    """A fitted movement: waypoints ``t`` (m,) [s], ``q`` (m, n) [rad], boundary
    condition ``bc``; per-joint fits; ``time_scale`` ≥ 1 (how much slower it plays)."""

    t: Vec
    q: npt.NDArray[np.float64]
    bc: BoundaryCondition
    joints: tuple[JointFit, ...]
    time_scale: float


def fit_waypoints(
    t: Vec,
    q: npt.NDArray[np.float64],
    bc: BoundaryCondition,
    lower: Vec,
    upper: Vec,
    velocity: Vec,
    acceleration: Vec,
    margin: float = math.radians(FIT_MARGIN_DEG),
) -> Fitted:
    """Scale and shift the spline through ``(t, q)`` into ``[lower + margin, upper −
    margin]`` (n,) [rad], per joint, and slow it down until its peak speed and
    acceleration are within ``velocity`` [rad/s] and ``acceleration`` [rad/s²] (n,):
    ``control.smoothing.fit_into_limits`` (the same shape, exactly inside; the peaks
    are the spline's exact ones, not samples), with each joint's fit in degrees.
    Raises ``TrajectoryError`` if some joint has no room."""
    f = fit_into_limits(t, q, bc, lower, upper, velocity, acceleration, margin)
    fits = tuple(
        JointFit(
            j + 1,
            round(float(f.scale[j]), 6),
            (round(math.degrees(f.a[j]), 3), round(math.degrees(f.b[j]), 3)),
            (round(math.degrees(f.lo[j]), 3), round(math.degrees(f.hi[j]), 3)),
        )
        for j in range(f.q.shape[1])
    )
    return Fitted(f.t, f.q, bc, fits, f.time_scale)


def fit_for_patient(entry: Entry, patient: Patient) -> Fitted:
    """``entry`` (one repetition at speed 1) fitted into ``patient``'s range of motion,
    within the plan's speed headroom and the patient's acceleration cap."""
    robot = load_robot(DEVICE, patient_profile(patient))
    if entry.row is not None:
        d = entry.row.definition
        t = np.asarray(d["t"], float)
        q = np.asarray(d["q"], float)
        q = np.radians(q) if d["units"] == "deg" else q
        bc: BoundaryCondition = d["bc"]
    else:
        cycle = trajectory(entry, robot)
        m = max(2, math.ceil(cycle.duration / FIT_SAMPLE_S) + 1)
        t = np.linspace(0.0, cycle.duration, m)
        q = cycle.evaluate(t)[0]
        bc = "clamped"  # the library's exercises start and end at rest
    limits = patient_limits(robot, patient)
    return fit_waypoints(t, q, bc, limits.lower, limits.upper, limits.velocity, limits.acceleration)
