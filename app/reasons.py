"""Why the safety layer stopped a session, as a template and its values.

A protective stop's reason is read by the therapist, in the dashboard's language. The
control process knows no language. So a reason travels as a :class:`Reason`: an
English template, the key of the French catalogue (``app.server.lang_fr.MESSAGES``,
marked with :func:`N_` so that the catalogue test finds it), and its values. The web
side writes it in the reader's language (``app.server.validation.reason_words``). The
English text (:meth:`Reason.english`) is the fault's ``message`` everywhere else:
logs, the journal, the record.

The values' rules, shared by every language:
- ``joint``: the joint's number (1-based), written in words ("Elbow", "Coude");
- a float: one decimal at most, trailing zeros dropped ("95.5", "95", French "95,5");
- an int or a str: as it is.

Imports nothing from the project: the safety layer and the runtime use it, and so
does the server.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["JOINT_WORDS", "N_", "Reason", "english_number"]

JOINT_WORDS = (  # the joints in the plain words of messages (as static/js/words.js)
    "Shoulder abduction",
    "Shoulder flexion",
    "Shoulder rotation",
    "Elbow",
    "Forearm rotation",
    "Wrist deviation",
    "Wrist flexion",
)


def N_(msgid: str) -> str:
    """``msgid`` unchanged: marks an English template that is translated later
    (gettext's ``N_``), so that the catalogue's scan finds it."""
    return msgid


def english_number(value: float) -> str:
    """One decimal at most, trailing zeros dropped, never ``-0``: ``95.5``, ``95``."""
    text = f"{value:.1f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _english_joint(joint: int) -> str:
    return JOINT_WORDS[joint - 1] if 1 <= joint <= len(JOINT_WORDS) else f"J{joint}"


@dataclass(frozen=True)
class Reason:
    """An English template (``str.format`` fields) and its values (module docstring)."""

    msgid: str
    params: Mapping[str, int | float | str] = field(default_factory=dict)

    def render(
        self,
        template: str | None = None,
        joint: Callable[[int], str] = _english_joint,
        number: Callable[[float], str] = english_number,
    ) -> str:
        """``template`` (the English one by default) filled with the values, the joint
        and the floats written by ``joint`` and ``number``."""
        values: dict[str, str] = {}
        for key, value in self.params.items():
            if key == "joint" and isinstance(value, int):
                values[key] = joint(value)
            elif isinstance(value, float):
                values[key] = number(value)
            else:
                values[key] = str(value)
        return (self.msgid if template is None else template).format(**values)

    def english(self) -> str:
        return self.render()

    def as_dict(self) -> dict[str, Any]:
        """For the status and the record (JSON)."""
        return {"msgid": self.msgid, "params": dict(self.params)}

    @classmethod
    def from_dict(cls, data: Any) -> Reason | None:
        """The reason :meth:`as_dict` wrote, or None for anything else."""
        if not isinstance(data, dict) or not isinstance(data.get("msgid"), str):
            return None
        params = data.get("params")
        if not isinstance(params, dict):
            return None
        clean = {str(k): v for k, v in params.items() if isinstance(v, int | float | str)}
        return cls(data["msgid"], clean)
