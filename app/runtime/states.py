"""The session state machine, shared by the runtime and its clients.

``idle → armed → running ⇄ paused → completed | stopped | faulted | aborted``;
``rearm`` takes ``stopped | faulted | aborted`` back to ``armed`` (never moving).
"""

from __future__ import annotations

__all__ = ["ACTIONS", "EXPECT", "LIVE", "STATES", "transition_event"]

STATES = ("idle", "armed", "running", "paused", "completed", "stopped", "faulted", "aborted")
LIVE = ("armed", "running", "paused")
ACTIONS: dict[str, tuple[str, ...]] = {
    "start": ("idle", "armed"),
    "pause": ("running",),
    "resume": ("paused",),
    "stop": ("armed", "running", "paused"),
    "estop": ("idle", "armed", "running", "paused", "completed", "stopped", "faulted", "aborted"),
    "rearm": ("stopped", "faulted", "aborted"),
}
# The states an action ends in (the same action asked again there is a no-op).
EXPECT: dict[str, tuple[str, ...]] = {
    "start": ("running", "completed", "faulted"),
    "pause": ("paused",),
    "resume": ("running",),
    "stop": ("stopped", "faulted"),
    "estop": ("stopped",),
    "rearm": ("armed",),
}


def transition_event(old: str, new: str, latched: bool, asked: str | None) -> str | None:
    """The journal event of a control process's transition ``old → new`` (or None).

    ``asked`` is the action under way, if any (``start``, ``rearm``, …).
    """
    if new == "running":
        return "resume" if old == "paused" else "start"
    if new == "paused":
        return "pause"
    if new == "faulted":
        return "fault"
    if new == "stopped":
        return "estop" if latched else "stop"
    if new == "completed":
        return "complete"
    if new == "armed" and old in ("stopped", "faulted", "aborted"):
        return "rearm"
    return None
