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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

from plant import InvalidParameter, PatientProfile, load_robot

__all__ = [
    "DEVICE",
    "JOINT_NAMES",
    "DeviceLimits",
    "FieldError",
    "InputInvalid",
    "device_limits",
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
    loc: tuple[str | int, ...]
    msg: str
    type: str = "value_error"

    def as_dict(self) -> dict[str, Any]:
        return {"loc": ["body", *self.loc], "msg": self.msg, "type": self.type}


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
            (name,), f"{name} needs {lim.n} values (one per joint J1..J{lim.n}), got {len(v)}"
        )
        for name, v in (("rom_lower_deg", lower), ("rom_upper_deg", upper))
        if len(v) != lim.n
    ]
    if errors:
        return errors
    for i, (lo, hi, dlo, dhi) in enumerate(
        zip(lower, upper, lim.lower_deg, lim.upper_deg, strict=True)
    ):
        joint = f"J{i + 1}"
        if not dlo <= lo <= dhi:
            errors.append(
                FieldError(
                    ("rom_lower_deg", i),
                    f"rom_lower_deg[{i}] ({joint}) = {lo}° is outside the device limits "
                    f"[{dlo}, {dhi}]°",
                )
            )
        if not dlo <= hi <= dhi:
            errors.append(
                FieldError(
                    ("rom_upper_deg", i),
                    f"rom_upper_deg[{i}] ({joint}) = {hi}° is outside the device limits "
                    f"[{dlo}, {dhi}]°",
                )
            )
        if lo >= hi:
            errors.append(
                FieldError(
                    ("rom_lower_deg", i),
                    f"rom_lower_deg[{i}] ({joint}) = {lo}° must be below "
                    f"rom_upper_deg[{i}] = {hi}°",
                )
            )
    return errors


def speed_message(joint: int, peak: float, allowed: float, limit: float, t: float) -> str:
    """A reference too fast for the headroom the plan must leave below the safety limit
    (``app.runtime.plan.REFERENCE_SPEED_FRACTION``). ``joint`` is 1-based; ``peak`` (the
    joint's fastest), ``allowed`` (the headroom's maximum) and ``limit`` (the safety
    layer's) in rad/s; ``t`` [s] on the plan's clock, when it first goes over."""
    name = JOINT_NAMES[joint - 1] if 1 <= joint <= len(JOINT_NAMES) else f"J{joint}"
    return (
        f"{name} would move at up to {math.degrees(peak):.1f}°/s (from t = {t:.2f} s); at most "
        f"{math.degrees(allowed):.1f}°/s is allowed ({allowed / limit:.0%} of the "
        f"{math.degrees(limit):.0f}°/s safety limit: the arm overshoots its reference), "
        "so play it slower"
    )
