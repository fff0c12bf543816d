"""The runtime's journal: every state transition, fault and e-stop, append-only.

One JSON object per line in ``<data_dir>/runtime/journal.jsonl``::

    {"v": 1, "seq": 17, "ts": 1765780000.123, "session": 12, "event": "fault",
     "state": "faulted", "from": "running", "reason": "Elbow: moving at 95°/s (mean over …",
     "who": null, "user_id": null, "via": null, "session_t": 12.345}

- ``seq`` counts up over the file's whole life (a restarted runtime continues it), and
  never below the highest ``seq`` the database already holds (``floor``: a data
  directory restored without its journal must not reuse numbers the web side would
  take for entries it already has);
- ``event`` is one of :data:`EVENTS`; ``state`` the state entered, ``from`` the one left
  (``assistance``: the state it happened in, ``from`` null, ``reason`` "50 % → 70 %");
- ``who``/``user_id`` name who asked (a username and user id, or null for the
  runtime's own decisions); ``via`` is ``estop-listener`` for STOPs that came to the
  runtime's own listener, ``dashboard`` for commands relayed by the web server;
- ``session_t`` is the session's own clock [s] (the telemetry's ``t``).

The web side ingests entries into the database (``app.server.events.ingest``,
idempotent on ``seq``) as they are pushed, and asks for ``since(seq)`` after a stall or
restart: nothing is lost while it is away. Each entry is written and handed to the OS
at once (it survives a crash of the runtime); a background thread fsyncs the file
within ``sync_s`` (a power loss loses at most that): an fsync in the e-stop path would
stall it behind the disk.
"""

from __future__ import annotations

import fcntl
import json
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["EVENTS", "Journal", "JournalBusy"]

TRANSITIONS = ("start", "pause", "resume", "fault", "estop", "rearm", "stop", "complete", "abort")
"""The events that change a session's state."""
EVENTS = (*TRANSITIONS, "assistance")  # assistance: a live change of level, no change of state


class JournalBusy(Exception):
    """Another runtime owns this data directory's journal."""


class Journal:
    def __init__(
        self,
        path: Path,
        now: Callable[[], float] = time.time,
        sync_s: float = 1.0,
        lock_timeout_s: float = 10.0,
        floor: int = 0,
    ) -> None:
        self.path, self.now, self.sync_s = path, now, sync_s
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(path, "a", encoding="utf-8")  # noqa: SIM115 - kept open
        self._own(lock_timeout_s)
        self.seq = floor  # the web side's highest stored seq: a lost file never reuses one
        for entry in self._read():
            self.seq = max(self.seq, int(entry.get("seq", 0)))
        if path.stat().st_size:
            with open(path, "rb") as f:
                f.seek(-1, os.SEEK_END)
                torn = f.read(1) != b"\n"
            if torn:  # a crash mid-write: end that line, or the next entry would join it
                self._f.write("\n")
                self._f.flush()
        self._lock = threading.Lock()
        self._dirty = threading.Event()
        self._closed = False
        self._syncer = threading.Thread(target=self._sync_loop, name="journal-sync", daemon=True)
        self._syncer.start()

    def _own(self, timeout: float) -> None:
        """One runtime per data directory: an exclusive lock on the journal, waited for
        (a runtime that outlived a crashed web server is still stopping its sessions)."""
        end = time.monotonic() + timeout
        while True:
            try:
                fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                return
            except BlockingIOError:
                if time.monotonic() >= end:
                    self._f.close()
                    raise JournalBusy(
                        f"another control runtime holds {self.path} (one runtime per data "
                        "directory)"
                    ) from None
                time.sleep(0.05)

    def _read(self) -> list[dict[str, Any]]:
        out = []
        with open(self.path, encoding="utf-8") as f:
            for line in f:
                try:
                    entry = json.loads(line)
                except ValueError:
                    continue  # a torn last line (a crash mid-write)
                if isinstance(entry, dict):
                    out.append(entry)
        return out

    def append(
        self,
        session: int,
        event: str,
        state: str | None,
        from_state: str | None = None,
        *,
        reason: str | None = None,
        who: str | None = None,
        user_id: int | None = None,
        via: str | None = None,
        session_t: float | None = None,
    ) -> dict[str, Any]:
        """Append one entry and return it (with its ``seq``)."""
        if event not in EVENTS:
            raise ValueError(f"unknown journal event {event!r}")
        with self._lock:
            self.seq += 1
            entry = {
                "v": 1,
                "seq": self.seq,
                "ts": round(self.now(), 6),
                "session": int(session),
                "event": event,
                "state": state,
                "from": from_state,
                "reason": reason,
                "who": who,
                "user_id": user_id,
                "via": via,
                "session_t": None if session_t is None else round(float(session_t), 4),
            }
            self._f.write(json.dumps(entry, separators=(",", ":")) + "\n")
            self._f.flush()
        self._dirty.set()
        return entry

    def since(self, seq: int) -> list[dict[str, Any]]:
        """Every entry with ``seq`` greater than ``seq``, oldest first."""
        with self._lock:
            self._f.flush()
        return [e for e in self._read() if int(e.get("seq", 0)) > seq]

    def _sync_loop(self) -> None:
        while not self._closed:
            self._dirty.wait()
            if self._closed:
                return
            self._dirty.clear()
            with self._lock:
                if self._f.closed:
                    return
                os.fsync(self._f.fileno())
            time.sleep(self.sync_s)

    def close(self) -> None:
        self._closed = True
        self._dirty.set()
        with self._lock:
            if not self._f.closed:
                self._f.flush()
                os.fsync(self._f.fileno())
                self._f.close()
