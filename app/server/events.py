"""Each session's timeline (``SessionEvent`` rows): from the runtime's journal, and from
the web side itself.

- ``ingest(db, entries)`` takes journal entries (the runtime supervisor's format, one
  JSON object each, below) and adds the ones not yet in the database. It is idempotent
  on ``seq``: ingesting the same entries again adds nothing, so the caller may replay
  the journal from any point after a restart. An entry that cannot be stored (a
  session this database does not have, an unknown version, a malformed field) is
  skipped, logged and counted; ``ingest`` never raises on an entry.
- ``record(db, session_id, kind, ...)`` adds an event the web side knows of itself,
  such as the start-up recovery that marks sessions a crash left live ``aborted``.

Both add to the caller's ORM session and flush; **the caller commits** (as with
``audit.record``), so an event commits together with whatever it describes. Ingest from
one thread at a time: idempotence is checked by reading the ``seq`` values already
stored, and two concurrent ingests of the same entry would meet the unique constraint.

A journal entry, version 1::

    {"v": 1, "seq": 17, "ts": 1765780000.123, "session": 12, "event": "estop",
     "state": "stopped", "from": "running", "reason": "…" | null, "who": "alice" | null,
     "user_id": 3 | null, "via": "estop-listener" | null, "session_t": 12.345 | null}

``ts`` is unix seconds (stored as aware UTC), ``session_t`` the session clock [s].

Two more effects of ingesting:

- an ``estop`` that came through the runtime's own listener (``via ==
  "estop-listener"``, so the web side never saw the request) is audited here,
  ``session.estop`` by ``user_id``, detail ``{"via": "estop-listener", "seq": …}``;
  every stop is then in the audit with who pressed it;
- the session row's ``fault`` moves forward only: it becomes the reason of the
  session's latest ``fault``, ``estop`` or ``abort`` (latest by ``seq``, and by time
  against web-side events; an older one ingested late changes nothing), and it is
  never cleared here: a re-arm, a start or a stop in the journal leave it as it is.
  The timeline, not the row, is the whole history (a fault, a re-arm and a stop are
  all in it).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from . import audit
from .models import EVENT_KINDS, SESSION_STATES, SessionEvent, TherapySession, User, utcnow
from .schemas import MAX_ID

__all__ = ["ENTERS", "FAULT_KINDS", "JOURNAL_VERSION", "ingest", "record", "timeline"]

log = logging.getLogger(__name__)

JOURNAL_VERSION = 1
FAULT_KINDS = ("fault", "estop", "abort")
"""Events whose ``reason`` is the session's fault (``TherapySession.fault``)."""
ENTERS = {
    "start": "running",
    "pause": "paused",
    "resume": "running",
    "fault": "faulted",
    "estop": "stopped",
    "rearm": "armed",
    "stop": "stopped",
    "complete": "completed",
    "abort": "aborted",
    "assistance": "running",  # a change of level, no change of state
}
"""The state each kind of event normally enters (``record``'s default)."""
ESTOP_LISTENER = "estop-listener"
MAX_SEQ = 2**63 - 1
WHO_LEN = 64  # SessionEvent.who


class _Skip(ValueError):
    """An entry that cannot be stored; the message is the counted reason."""


@dataclass(frozen=True)
class _Entry:
    seq: int
    session_id: int
    at: datetime
    kind: str
    state: str
    from_state: str | None
    reason: str | None
    who: str | None
    user_id: int | None
    via: str | None
    session_t: float | None


def _int(entry: Mapping[str, Any], key: str, low: int, high: int, optional: bool = False) -> Any:
    value = entry.get(key)
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise _Skip(f"bad {key}")
    return value


def _text(entry: Mapping[str, Any], key: str, allowed: tuple[str, ...] | None = None) -> Any:
    value = entry.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or (allowed is not None and value not in allowed):
        raise _Skip(f"bad {key}")
    return value.replace("\x00", "")  # no database column stores NUL


def _number(entry: Mapping[str, Any], key: str, optional: bool) -> float | None:
    value = entry.get(key)
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _Skip(f"bad {key}")
    return float(value)


def _parse(entry: Any) -> _Entry:
    if not isinstance(entry, Mapping):
        raise _Skip("not an object")
    if entry.get("v") != JOURNAL_VERSION:
        raise _Skip("unsupported version")
    kind = _text(entry, "event", EVENT_KINDS)
    if kind is None:
        raise _Skip("bad event")
    state = _text(entry, "state", SESSION_STATES)
    if state is None:  # the journal allows it: the state the event normally enters
        state = ENTERS[kind]
    ts = _number(entry, "ts", optional=False)
    assert ts is not None
    try:
        at = datetime.fromtimestamp(ts, UTC)
    except (OverflowError, OSError, ValueError):
        raise _Skip("bad ts") from None
    who = _text(entry, "who")
    return _Entry(
        seq=_int(entry, "seq", 0, MAX_SEQ),
        session_id=_int(entry, "session", 1, MAX_ID),
        at=at,
        kind=kind,
        state=state,
        from_state=_text(entry, "from", SESSION_STATES),
        reason=_text(entry, "reason"),
        who=None if who is None else who[:WHO_LEN],
        user_id=_int(entry, "user_id", 1, MAX_ID, optional=True),
        via=_text(entry, "via"),
        session_t=_number(entry, "session_t", optional=True),
    )


def ingest(db: Session, entries: Iterable[Any], *, skipped: Counter[str] | None = None) -> int:
    """Add the journal ``entries`` not stored yet; returns how many were added.

    Entries already stored (same ``seq``, also twice in one call) add nothing. Entries
    that cannot be stored are skipped, logged and counted in ``skipped`` (by reason:
    ``"unknown session"``, ``"bad seq"``, ...) when a counter is given. Flushes; the
    caller commits.
    """
    counts: Counter[str] = Counter()
    parsed: dict[int, _Entry] = {}
    stored: set[int | None] = set()
    known: set[int] = set()
    for raw in entries:
        try:
            e = _parse(raw)
        except _Skip as why:
            counts[str(why)] += 1
            continue
        parsed.setdefault(e.seq, e)  # the first of duplicates in one batch
    if parsed:
        stored = set(db.scalars(select(SessionEvent.seq).where(SessionEvent.seq.in_(list(parsed)))))
        ids = {e.session_id for e in parsed.values()}
        known = set(db.scalars(select(TherapySession.id).where(TherapySession.id.in_(ids))))
    new: list[_Entry] = []
    for seq in sorted(parsed):
        e = parsed[seq]
        if seq in stored:
            continue
        if e.session_id not in known:
            counts["unknown session"] += 1
            continue
        new.append(e)
    if counts:
        log.warning("session events: skipped %s", dict(counts))
        if skipped is not None:
            skipped.update(counts)
    if not new:
        return 0
    faulted = [e for e in new if e.kind in FAULT_KINDS and e.reason is not None]
    last_fault_stored: dict[int, tuple[int | None, datetime | None]] = {
        sid: (seq, at)
        for sid, seq, at in db.execute(
            select(SessionEvent.session_id, func.max(SessionEvent.seq), func.max(SessionEvent.at))
            .where(
                SessionEvent.session_id.in_({e.session_id for e in faulted}),
                SessionEvent.kind.in_(FAULT_KINDS),
                SessionEvent.reason.is_not(None),
            )
            .group_by(SessionEvent.session_id)
        )
    }
    users = _usernames(db, {e.user_id for e in new if e.user_id is not None})
    for e in new:
        who = e.who if e.who is not None or e.user_id is None else users.get(e.user_id)
        db.add(
            SessionEvent(
                session_id=e.session_id,
                seq=e.seq,
                at=e.at,
                kind=e.kind,
                state=e.state,
                from_state=e.from_state,
                reason=e.reason,
                who=who,
                session_t=e.session_t,
            )
        )
        if e.kind == "estop" and e.via == ESTOP_LISTENER:
            user = db.get(User, e.user_id) if e.user_id is not None else None
            audit.record(
                db,
                user,
                "session.estop",
                f"session:{e.session_id}",
                {"via": ESTOP_LISTENER, "seq": e.seq},
            )
    last_fault = {e.session_id: e for e in faulted}  # ascending seq: the last one wins
    for session_id, e in last_fault.items():
        last_seq, last_at = last_fault_stored.get(session_id, (None, None))
        if (last_seq is not None and last_seq > e.seq) or (last_at is not None and last_at > e.at):
            continue  # a later fault is stored already: this one is history
        _fault_forward(db, session_id, e.kind, e.reason)
    db.flush()
    return len(new)


def record(
    db: Session,
    session_id: int,
    kind: str,
    *,
    state: str | None = None,
    from_state: str | None = None,
    reason: str | None = None,
    who: str | None = None,
    session_t: float | None = None,
    at: datetime | None = None,
) -> SessionEvent:
    """Add an event the web side knows of itself (no ``seq``); returns it.

    ``state`` defaults to the state ``kind`` enters (``ENTERS``: ``abort`` → ``aborted``).
    ``at`` defaults to now. A ``fault``, ``estop`` or ``abort`` with a ``reason`` also
    sets the session row's ``fault`` (it is the latest fault). Flushes; the caller
    commits. Raises ``ValueError`` for an unknown kind or state (a programming error).
    """
    if kind not in EVENT_KINDS:
        raise ValueError(f"unknown session event kind {kind!r}")
    state = ENTERS[kind] if state is None else state
    for name, value in (("state", state), ("from_state", from_state)):
        if value is not None and value not in SESSION_STATES:
            raise ValueError(f"unknown session {name} {value!r}")
    event = SessionEvent(
        session_id=session_id,
        seq=None,
        at=utcnow() if at is None else at,
        kind=kind,
        state=state,
        from_state=from_state,
        reason=reason,
        who=None if who is None else who[:WHO_LEN],
        session_t=session_t,
    )
    db.add(event)
    _fault_forward(db, session_id, kind, reason)
    db.flush()
    return event


def timeline(db: Session, session_id: int) -> list[SessionEvent]:
    """The session's events, oldest first (by time; ties in the order stored)."""
    return list(
        db.scalars(
            select(SessionEvent)
            .where(SessionEvent.session_id == session_id)
            .order_by(SessionEvent.at, SessionEvent.id)
        )
    )


def _fault_forward(db: Session, session_id: int, kind: str, reason: str | None) -> None:
    if kind not in FAULT_KINDS or reason is None:
        return  # never cleared here: a re-arm does not erase the fault
    row = db.get(TherapySession, session_id)
    if row is not None and row.fault != reason:
        row.fault = reason


def _usernames(db: Session, ids: set[int]) -> dict[int, str]:
    if not ids:
        return {}
    rows = db.execute(select(User.id, User.username).where(User.id.in_(ids)))
    return {uid: name for uid, name in rows}
