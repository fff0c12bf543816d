"""The runtime's events, into the database: the web side of the journal.

The control runtime (``app.runtime.supervisor``, its own process) owns the sessions; the
web server records what it reports. :class:`RuntimeSync` is subscribed to the runtime
client (``app.runtime.manager.RuntimeManager.subscribe``) and runs in its dispatcher
thread, never in the runtime's path:

- ``journal`` entries (every transition, fault and e-stop) → the session's timeline
  (``app.server.events.ingest``, idempotent on ``seq``; it also keeps the row's
  ``fault``: a re-arm never erases it), the row's state and times, and an audit entry
  per transition;
- ``status`` → the row's progress, loop health and metrics, at most every 2 s per
  session (each commit is a disk sync);
- ``ended`` → the final status;
- ``runtime_lost`` → sessions that were live become ``aborted``.

At start-up (:meth:`recover`) it ingests the journal entries the database does not
have yet (a runtime that outlived a web crash wrote them), then marks sessions the
database still shows live as ``aborted``: nothing moves until a therapist re-arms.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from sqlalchemy import func, select

from ..runtime.manager import RuntimeManager, loop_health
from ..runtime.states import LIVE
from . import events
from .models import AuditEntry, SessionEvent, TherapySession, utcnow

__all__ = ["RuntimeSync"]

log = logging.getLogger("exorehab.runtime.sync")

QUIET_EVERY_S = 2.0
RETRY_S = 2.0
ENDED = ("completed", "stopped", "faulted", "aborted")


class RuntimeSync:
    def __init__(self, runtime: RuntimeManager, sessionmaker: Any) -> None:
        self.rt, self.sessionmaker = runtime, sessionmaker
        self._last_quiet: dict[int, float] = {}
        self._lock = threading.Lock()
        self._behind = False  # a journal entry could not be stored: catch up
        self._tried = 0.0
        runtime.subscribe(self.on_event)

    # ---------------------------------------------------------------- start-up
    def last_seq(self) -> int:
        """The highest journal ``seq`` stored: the runtime's journal starts above it."""
        with self._lock, self.sessionmaker() as db:
            return int(db.scalar(select(func.max(SessionEvent.seq))) or 0)

    def recover(self) -> int:
        """Catch up with the journal, then abort what a crash left live (returns how many)."""
        last = self.last_seq()
        try:
            missed = self.rt.journal_since(int(last))
        except Exception as exc:  # the runtime is not up: recovery still aborts
            log.error("could not read the runtime journal: %s", exc)
            missed = []
        for entry in missed:
            self._journal(entry)
        return self._abort_live("the server stopped while the session was {was}")

    def _abort_live(self, why: str, only: list[int] | None = None) -> int:
        with self._lock, self.sessionmaker() as db:
            q = select(TherapySession).where(TherapySession.state.in_(LIVE))
            if only is not None:
                q = q.where(TherapySession.id.in_(only))
            rows = list(db.scalars(q))
            for r in rows:
                was = r.state
                reason = why.format(was=was) + "; nothing moves until it is re-armed"
                r.state = "aborted"
                r.ended_at = utcnow()
                events.record(db, r.id, "abort", from_state=was, reason=reason)
                db.add(
                    AuditEntry(
                        user_id=None,
                        action="session.aborted",
                        target=f"session:{r.id}",
                        detail={"was": was},
                    )
                )
            db.commit()
            return len(rows)

    # ---------------------------------------------------------------- events
    def on_event(self, msg: dict[str, Any]) -> None:
        """One runtime event. A database error (a full pool, a restart) loses nothing:
        the journal is read again from the last stored ``seq`` once the database
        answers (at most every ``RETRY_S``); statuses are only the latest anyway."""
        try:
            if self._behind and time.monotonic() - self._tried >= RETRY_S:
                self._tried = time.monotonic()
                for entry in self.rt.journal_since(self.last_seq()):
                    self._journal(entry)
                self._behind = False
                log.info("runtime journal caught up")
            self._event(msg)
        except Exception as exc:
            if not self._behind:
                log.error("runtime event not stored (%s): will catch up from the journal", exc)
            self._behind, self._tried = True, time.monotonic()

    def _event(self, msg: dict[str, Any]) -> None:
        ev = msg.get("ev")
        if ev == "journal":
            self._journal(msg["entry"])
        elif ev == "status":
            self._status(int(msg["session"]), msg["status"], quiet=True)
        elif ev == "ended":
            self._status(int(msg["session"]), msg["status"], quiet=False, ended=True)
        elif ev == "runtime_lost":
            self._abort_live(
                "the control runtime ended while the session was {was}",
                only=list(msg.get("sessions") or []),
            )

    def _journal(self, entry: dict[str, Any]) -> None:
        with self._lock, self.sessionmaker() as db:
            if not events.ingest(db, [entry]):
                return  # already stored (a replay), or not ours
            row = db.get(TherapySession, int(entry["session"]))
            if row is None:
                return
            if entry.get("event") == "assistance":
                db.commit()  # a change of level, not of state: audited by the API's request
                return
            new, old = entry.get("state"), entry.get("from")
            if new:
                row.state = new
            if new == "running" and row.started_at is None:
                row.started_at = utcnow()
            if new in ENDED:
                row.ended_at = utcnow()
            if entry.get("event") != "estop" or entry.get("via") != "estop-listener":
                # a listener's e-stop is audited by events.ingest, with who pressed it
                db.add(
                    AuditEntry(
                        user_id=None,
                        action=f"session.{new}",
                        target=f"session:{row.id}",
                        detail={"from": old, "fault": entry.get("reason"), "seq": entry["seq"]},
                    )
                )
            db.commit()

    def _status(self, sid: int, status: dict[str, Any], quiet: bool, ended: bool = False) -> None:
        """A status into the row. ``ended``: the process's last one (the runtime's
        ``ended`` event); ``loop_health.process_ended`` then says the record holds it,
        and a relaunch's first status clears it."""
        now = time.monotonic()
        if quiet and now - self._last_quiet.get(sid, 0.0) < QUIET_EVERY_S:
            return
        self._last_quiet[sid] = now
        with self._lock, self.sessionmaker() as db:
            row = db.get(TherapySession, sid)
            if row is None:
                return
            for key in ("progress", "exercise_index", "repetition"):
                if status.get(key) is not None:
                    setattr(row, key, status[key])
            if status.get("loop") is not None:
                row.loop_health = loop_health(row.loop_health, status)
            if ended or (row.loop_health or {}).get("process_ended"):
                row.loop_health = {**(row.loop_health or {}), "process_ended": ended}
            if status.get("metrics") is not None:
                row.metrics = status["metrics"]
            db.commit()
