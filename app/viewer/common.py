"""What both sides of the 3D views share, without viser: the errors and a session
view's setup (the web process imports this; only the viewer process imports viser)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["SessionSetup", "ViewerBusy", "ViewerError"]


class ViewerError(RuntimeError):
    """A view could not be started (the relay closes the socket saying so, 1011)."""


class ViewerBusy(ViewerError):
    """A cap on views refuses one more (the message says which; the relay: 4429)."""


@dataclass(frozen=True)
class SessionSetup:
    """What a session view needs: the patient (``PatientProfile`` fields), the range of
    motion (7,) [deg] (``None``: the device's), and the rest pose q0 (7,) [rad] drawn until
    the first frame."""

    patient: dict[str, Any] = field(default_factory=dict)
    rom_lower_deg: tuple[float, ...] | None = None
    rom_upper_deg: tuple[float, ...] | None = None
    q0: tuple[float, ...] | None = None
