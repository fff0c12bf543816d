"""What a session asks the control process for. Plain data: it is pickled across."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["PlanItem", "SessionSpec", "spec_from_dict", "spec_to_dict"]


@dataclass(frozen=True)
class PlanItem:
    exercise_id: str
    repetitions: int = 1
    speed: float = 1.0
    definition: dict[str, Any] | None = None  # a custom exercise's stored definition
    rest_s: float = 0.0  # [s] rest between repetitions, holding still at the start pose


@dataclass(frozen=True)
class SessionSpec:
    session_id: int
    mode: str  # passive | active | assistive | assessment
    plan: tuple[PlanItem, ...]
    controller: str
    gains: dict[str, Any] = field(default_factory=dict)
    plant: dict[str, Any] = field(default_factory=lambda: {"kind": "sim"})
    clock: str = "realtime"  # realtime | fast
    patient: dict[str, Any] = field(default_factory=dict)  # PatientProfile fields
    rom_lower_deg: tuple[float, ...] | None = None
    rom_upper_deg: tuple[float, ...] | None = None
    q0: tuple[float, ...] | None = None  # where the simulated arm rests at start [rad]
    assistance: float = 0.5  # assistive mode's level in [0, 1]
    heartbeat_timeout_s: float = 0.5
    # the deployment's real-time policy (Settings.deadline_*), see app.safety.SafetyConfig
    max_missed_per_s: int = 50
    max_gap_s: float = 0.02
    braked_linger_s: float = 120.0  # stopped/faulted: braked and recorded, then exit
    rt_cpu: int | None = None  # the CPU the real-time loop is pinned to (app.runtime.cpu)
    # mode "assessment" only: {"kind": "rom-active", "joints": [0-based...]}
    # (control.assessment; the plan is then empty)
    assessment: dict[str, Any] | None = None
    # mode "teach" only (teach and replay: every joint transparent, the arm recorded):
    # {"duration_s": s, "demonstration": {"exercise_id", "definition"} | None}; on the
    # simulated plant a demonstration is played by a simulated therapist's hand
    # (plant.human.TherapistHand); the plan is then empty
    teach: dict[str, Any] | None = None


def spec_to_dict(spec: SessionSpec) -> dict[str, Any]:
    """JSON-ready form of ``spec`` (the runtime protocol's ``launch``)."""
    return asdict(spec)


def spec_from_dict(d: dict[str, Any]) -> SessionSpec:
    """Inverse of :func:`spec_to_dict`; unknown keys are refused (``TypeError``)."""
    d = dict(d)
    d["plan"] = tuple(PlanItem(**item) for item in d.get("plan", ()))
    for key in ("rom_lower_deg", "rom_upper_deg", "q0"):
        if d.get(key) is not None:
            d[key] = tuple(float(x) for x in d[key])
    return SessionSpec(**d)
