"""A session's timeline: ``GET /api/v1/sessions/{id}/events``.

The same access rule as ``GET /sessions/{id}`` (``sessions.owned_session``: the owner or
an admin, anyone else 404). Oldest first. Mounted before the sessions router, so its
path is never taken by one of that router's.
"""

from __future__ import annotations

from datetime import datetime

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict

from .. import events
from ..security import SessionDep
from ..validation import fault_words
from .sessions import OwnedSession

router = APIRouter(prefix="/sessions", tags=["sessions"])


class EventPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    seq: int | None  # the runtime journal's number; None for events the web side recorded
    at: datetime
    kind: str  # start | pause | resume | fault | estop | rearm | stop | complete | abort
    state: str  # the state entered
    from_state: str | None
    reason: str | None  # plain words, e.g. the fault
    who: str | None  # the username, when a person did it
    session_t: float | None  # the session clock [s]


class SessionEvents(BaseModel):
    session_id: int
    events: list[EventPublic]


@router.get("/{session_id}/events", responses={404: {"description": "no such session of yours"}})
def session_events(row: OwnedSession, db: SessionDep) -> SessionEvents:
    """The session's events (start, pause, fault with its reason, e-stop, re-arm, …).

    A reason in the reader's language where it can be written from its template: the
    session's last fault (its reason is kept with the record), and any reason without
    values (``validation.fault_words``); other reasons in the runtime's English."""
    reasons = [(row.loop_health or {}).get("fault_reason")]
    out = [EventPublic.model_validate(e) for e in events.timeline(db, row.id)]
    for e in out:
        e.reason = fault_words(e.reason, reasons)
    return SessionEvents(session_id=row.id, events=out)
