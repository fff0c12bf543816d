"""Domain checks of API input against the plant's own limits, with errors naming fields.

The plant is the one source of truth for physical ranges:

- height, mass, arm side and MAS level: ``plant.PatientProfile`` validates itself;
- segment lengths: ``plant.load_robot("ets-marse", profile)`` fits the device to them
  and refuses lengths outside its adjustment range;
- range of motion: inside ``robot.lower``/``robot.upper`` (converted to degrees), with
  lower < upper on every joint, ``robot.n`` values each.

Every problem found is reported (not just the first), as FastAPI reports its own
validation errors: ``{"loc": ["body", field, (index)], "msg": ..., "type": ...}``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

from plant import InvalidParameter, PatientProfile, load_robot

from ..reasons import JOINT_WORDS, Reason
from . import lang_fr
from .i18n import N_, current, number, tr

__all__ = [
    "DEVICE",
    "JOINT_NAMES",
    "JOINT_WORDS",
    "DeviceLimits",
    "FieldError",
    "InputInvalid",
    "apart",
    "device_limits",
    "fault_words",
    "joint_word",
    "limit_message",
    "plain_degrees",
    "speed_message",
    "validate_patient",
]

DEVICE = "ets-marse"
JOINT_NAMES = (  # the device's joints as clinicians name them (as static/js/dom.js JOINTS)
    "J1 shoulder horizontal abduction/adduction",
    "J2 shoulder flexion/extension",
    "J3 shoulder internal/external rotation",
    "J4 elbow flexion/extension",
    "J5 forearm pronation/supination",
    "J6 wrist radial/ulnar deviation",
    "J7 wrist flexion/extension",
)
_PROFILE_FIELDS = ("height_m", "mass_kg", "arm_side", "mas_level")
_SEGMENT_FIELDS = ("upper_arm_m", "forearm_m")


@dataclass(frozen=True)
class FieldError:
    """One problem: ``msg`` in plain words for a person; ``loc`` (the field's path) and
    ``ctx`` (e.g. ``{"joint": 4, "value_deg": 150.0, "limit_deg": 120.0}``: the joint
    1-based, numbers in degrees) for scripts."""

    loc: tuple[str | int, ...]
    msg: str
    type: str = "value_error"
    ctx: Mapping[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"loc": ["body", *self.loc], "msg": self.msg, "type": self.type}
        if self.ctx is not None:
            out["ctx"] = dict(self.ctx)
        return out


class InputInvalid(ValueError):
    """Input failed a domain check; the API answers 422 with every ``FieldError``."""

    def __init__(self, errors: Sequence[FieldError]) -> None:
        super().__init__("; ".join(f"{'.'.join(map(str, e.loc))}: {e.msg}" for e in errors))
        self.errors = list(errors)

    @classmethod
    def one(cls, field: str, msg: str) -> InputInvalid:
        return cls([FieldError((field,), msg)])


@dataclass(frozen=True)
class DeviceLimits:
    lower_deg: tuple[float, ...]  # (n,) [deg]
    upper_deg: tuple[float, ...]  # (n,) [deg]

    @property
    def n(self) -> int:
        return len(self.lower_deg)


@cache
def device_limits() -> DeviceLimits:
    """The device's joint limits in degrees (rounded to 1e-6 so that 120.0 is 120.0)."""
    robot = load_robot(DEVICE)
    return DeviceLimits(
        tuple(round(math.degrees(float(v)), 6) for v in robot.lower),
        tuple(round(math.degrees(float(v)), 6) for v in robot.upper),
    )


def validate_patient(values: Mapping[str, Any]) -> None:
    """Check a complete patient record (after a PATCH is merged); raise ``InputInvalid``."""
    errors: list[FieldError] = []
    for name in _PROFILE_FIELDS:
        try:
            PatientProfile(**{name: values[name]})
        except InvalidParameter as e:
            errors.append(FieldError((name,), _naming(name, e)))
    for name in _SEGMENT_FIELDS:
        if values.get(name) is None:
            continue
        try:
            load_robot(DEVICE, PatientProfile(**{name: values[name]}))
        except InvalidParameter as e:
            errors.append(FieldError((name,), _naming(name, e)))
    if not errors:  # every field alone is fine: now the whole profile on the device
        try:
            profile = PatientProfile(
                height_m=values["height_m"],
                mass_kg=values["mass_kg"],
                arm_side=values["arm_side"],
                upper_arm_m=values.get("upper_arm_m"),
                forearm_m=values.get("forearm_m"),
                mas_level=values["mas_level"],
            )
            load_robot(DEVICE, profile)
        except InvalidParameter as e:
            errors.append(FieldError(("profile",), str(e)))
    errors += _rom_errors(values["rom_lower_deg"], values["rom_upper_deg"])
    if errors:
        raise InputInvalid(errors)


def _naming(field: str, error: Exception) -> str:
    """The plant's message, prefixed with the API's field name unless it says it already."""
    text = str(error)
    return text if field in text else f"{field}: {text}"


def _rom_errors(lower: Sequence[float], upper: Sequence[float]) -> list[FieldError]:
    lim = device_limits()
    errors = [
        FieldError(
            (name,),
            tr(
                "the range of motion ({what}) needs {n} values, one per joint "
                "J1 to J{n}; got {got}",
                what=what,
                n=lim.n,
                got=len(v),
            ),
        )
        for name, what, v in (
            ("rom_lower_deg", tr("lowest angles"), lower),
            ("rom_upper_deg", tr("highest angles"), upper),
        )
        if len(v) != lim.n
    ]
    if errors:
        return errors
    for i, (lo, hi, dlo, dhi) in enumerate(
        zip(lower, upper, lim.lower_deg, lim.upper_deg, strict=True)
    ):
        for name, value in (("rom_lower_deg", lo), ("rom_upper_deg", hi)):
            if not dlo <= value <= dhi:
                bound = dhi if value > dhi else dlo
                errors.append(
                    FieldError(
                        (name, i),
                        tr(
                            "{joint}: {value} is past the device's limit of {bound}",
                            joint=joint_word(i + 1),
                            value=plain_degrees(value),
                            bound=plain_degrees(bound),
                        ),
                        ctx={"joint": i + 1, "value_deg": value, "limit_deg": bound},
                    )
                )
        if lo >= hi:
            errors.append(
                FieldError(
                    ("rom_lower_deg", i),
                    tr(
                        "{joint}: the range must start below where it ends "
                        "({lower} is not below {upper})",
                        joint=joint_word(i + 1),
                        lower=plain_degrees(lo),
                        upper=plain_degrees(hi),
                    ),
                    ctx={"joint": i + 1, "lower_deg": lo, "upper_deg": hi},
                )
            )
    return errors


def joint_word(joint: int) -> str:
    """Joint ``joint`` (1-based) in plain words, in the request's language ("Elbow",
    "Coude"); ``J9`` for one the device lacks."""
    table = lang_fr.JOINT_WORDS if current() == "fr" else JOINT_WORDS
    return table[joint - 1] if 1 <= joint <= len(table) else f"J{joint}"


def fault_words(text: str | None, reasons: Iterable[Any]) -> str | None:
    """A runtime fault's ``text`` (English) in the request's language: written from
    the first of ``reasons`` (``app.reasons.Reason`` dicts) that is this very fault
    (its English is ``text``). A reason without values is its own template: such a
    text is looked up as it is (``tr``: itself when the catalogue lacks it, a free-text
    reason)."""
    if text is None or current() == "en":
        return text
    for data in reasons:
        reason = Reason.from_dict(data)
        if reason is not None and reason.english() == text:
            return reason.render(tr(reason.msgid), joint=joint_word, number=number)
    return tr(text) if "{" not in text else text


def plain_degrees(value: float, unit: str = "°", digits: int = 1) -> str:
    """A number as a person writes it: ``150°``, ``95.5°``, ``-10°`` (to ``digits``
    decimals, trailing zeros dropped, never ``-0``; French ``95,5°``: ``i18n.number``);
    ``unit`` follows it."""
    return number(value, digits) + unit


_LIMIT_WORDS = {  # how a LimitViolation's limit reads in a message (the plan's speed:
    # speed_message); the template's {whose} is "patient's" or "device's"
    "velocity": (
        "°/s",
        N_(
            "{joint}: the exercise moves at up to {value}, over the {whose} speed limit of "
            "{bound} {at}"
        ),
    ),
    "acceleration": (
        "°/s²",
        N_(
            "{joint}: the exercise accelerates at up to {value}, over the {whose} "
            "acceleration limit of {bound} {at}"
        ),
    ),
    "torque": (
        " N·m",
        N_(
            "{joint}: the exercise needs up to {value}, over the {whose} torque limit of "
            "{bound} {at}"
        ),
    ),
}
_LIMIT_OTHER = N_("{joint}: the exercise reaches {value}, over the {whose} limit of {bound} {at}")


def limit_message(joint: int, limit: str, value: float, bound: float, t: float, whose: str) -> str:
    """A reference that breaks a limit, in plain words: ``"Elbow: the exercise reaches
    125°, past the patient's limit of 110° (at 2.00 s)"``. ``joint`` is 1-based;
    ``limit`` is ``control.references.LimitViolation.limit``; angles ``value``/``bound``
    in rad (rad/s, rad/s²), torques in N·m; ``t`` [s]; ``whose`` the limit's owner
    ("patient's" or "device's")."""
    name, at = joint_word(joint), tr("(at {t} s)", t=number(t, 2, fixed=True))
    whose = tr("patient's") if whose == "patient's" else tr("device's")
    if limit == "finite" or not (math.isfinite(value) and math.isfinite(bound)):
        return tr(
            "{joint}: the exercise's reference is not a finite number {at}", joint=name, at=at
        )
    if limit in ("lower position", "upper position"):
        reached, edge = apart(math.degrees(value), math.degrees(bound), "°")
        return tr(
            "{joint}: the exercise reaches {value}, past the {whose} limit of {bound} {at}",
            joint=name,
            value=reached,
            whose=whose,
            bound=edge,
            at=at,
        )
    unit, template = _LIMIT_WORDS.get(limit, ("", _LIMIT_OTHER))
    if limit != "torque":
        value, bound = math.degrees(value), math.degrees(bound)
    shown, cap = apart(value, bound, unit)
    return tr(template, joint=name, value=shown, whose=whose, bound=cap, at=at)


def apart(value: float, bound: float, unit: str) -> tuple[str, str]:
    """``value`` and ``bound`` written with as few decimals (0.1 at least, 0.0001 at
    most) as tell them apart: never "1.66 rad exceeds 1.66 rad"."""
    for digits in range(1, 5):
        a, b = f"{value:.{digits}f}", f"{bound:.{digits}f}"
        if a != b:
            break
    return plain_degrees(float(a), unit, digits), plain_degrees(float(b), unit, digits)


def speed_message(joint: int, peak: float, allowed: float, limit: float, t: float) -> str:
    """A reference too fast for the headroom the plan must leave below the safety limit
    (``app.runtime.plan.REFERENCE_SPEED_FRACTION``). ``joint`` is 1-based; ``peak`` (the
    joint's fastest), ``allowed`` (the headroom's maximum) and ``limit`` (the safety
    layer's) in rad/s; ``t`` [s] on the plan's clock, when it first goes over."""
    return tr(
        "{joint}: the exercise would move at up to {peak}°/s (from {t} s); at most "
        "{allowed}°/s is allowed ({share}% of the {limit}°/s safety limit: the arm "
        "overshoots its reference), so play it slower",
        joint=joint_word(joint),
        peak=number(math.degrees(peak), 1, fixed=True),
        t=number(t, 2, fixed=True),
        allowed=number(math.degrees(allowed), 1, fixed=True),
        share=f"{allowed / limit * 100:.0f}",
        limit=f"{math.degrees(limit):.0f}",
    )
