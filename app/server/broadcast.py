"""One broadcaster per watched session: the live stream's messages, read and encoded once.

Every ``WS /sessions/{id}/stream`` used to poll the runtime and build and encode its own
JSON 30 times a second: the web process's cost grew with the number of open streams
(200 streams made ``/healthz`` take seconds). Here a session's watchers share one
:class:`Broadcaster`, a task on the server's event loop which, once per tick
(``period``, 1/30 s):

1. reads the runtime once (``read(session_id, after)``, :data:`Read`): the session's
   head (``{state, fault, progress, latched, loop, exercise_index, repetition}``) and
   its frames newer than the last tick's;
2. encodes the message ``{**head, "frames": rows}`` once (``encode``, compact JSON);
3. hands the same string to every subscriber's bounded queue (:class:`Subscriber`).

A subscriber's socket is written by its own coroutine (:func:`pump`), so a slow or
stalled client never delays the others or the tick. **A subscriber that falls behind
drops its oldest messages** (the queue holds ``queue`` messages, 8 by default: ~0.27 s
of stream); :attr:`Subscriber.dropped` counts them. Live plots then miss those frames;
nothing queues without bound.

**A late tick sends only the newest** ``max_rows`` frames (30: 0.3 s; a tick on time
carries ~3), :attr:`Broadcaster.skipped` counts the others. Measured with 200 streams
on a starved web process (``scripts/bench_streams.py``, VM load ≈ 8): a tick late by a
second made 100-frame messages, each costlier to send to every socket (framing,
per-connection deflate), which made the next tick later still; without the cap one run
ended with 90 KB messages and ``/healthz`` at 13 s.

A subscriber that joins a running broadcaster gets, in its first message, the frames
the broadcaster has already sent (up to ``history`` rows, the runtime's own 6 s at
100 Hz), as the first message of a stream always did; that message is encoded once
for all who joined in the same tick, and is the same string as the others' when
nothing had been sent before.

**Lifetime.** The broadcaster starts with its first subscriber and ends when its last
one leaves (the task is cancelled at once). A session that has ended keeps its
broadcaster while someone watches it: the page shows the final state, the stream keeps
its 30 Hz cadence (clients rely on it: the UI reconnects when a stream closes, and a
stopped or faulted session may be re-armed and started again, on the same stream), and
it costs one read and one encode per tick whatever the number of watchers. If ``read``
raises, the broadcaster ends and its subscribers' streams close (a browser reconnects).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections import deque
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

__all__ = ["Broadcaster", "Broadcasts", "Read", "Row", "Subscriber", "encode_json", "pump"]

log = logging.getLogger(__name__)

Row = list[float | None]
Read = Callable[[int, int], tuple[int, dict[str, Any], list[Row]]]
"""``read(session_id, after) -> (last, head, rows)``: the session's head fields and its
frames newer than index ``after`` (``-1``: all kept), ``last`` the newest's index."""

PERIOD_S = 1 / 30  # [s] the stream's ~30 Hz
QUEUE = 8  # messages a subscriber may fall behind before dropping its oldest
HISTORY = 600  # rows a late joiner gets at once (the runtime keeps 6 s at 100 Hz)
MAX_ROWS = 30  # rows one tick sends at most (0.3 s at 100 Hz; a tick on time has ~3)


def encode_json(message: Any) -> str:
    """Compact JSON, as Starlette's ``send_json`` writes it."""
    return json.dumps(message, separators=(",", ":"), ensure_ascii=False)


class Subscriber:
    """One stream's bounded queue of encoded messages (``None``: the broadcaster ended)."""

    def __init__(self, size: int) -> None:
        self._q: asyncio.Queue[str | None] = asyncio.Queue(maxsize=size)
        self.dropped = 0  # messages dropped because this subscriber fell behind
        self.joined = False  # has had its first message (with the history)

    def offer(self, item: str | None) -> None:
        """Queue ``item`` without waiting: when full, the oldest message goes."""
        if self._q.full():
            self._q.get_nowait()
            self.dropped += 1
        self._q.put_nowait(item)

    async def get(self) -> str | None:
        return await self._q.get()

    def pending(self) -> int:
        return self._q.qsize()


class Broadcaster:
    """One session's stream: read once, encode once, offer to all (module docstring)."""

    def __init__(
        self,
        session_id: int,
        read: Read,
        encode: Callable[[Any], str] = encode_json,
        history: int = HISTORY,
        max_rows: int = MAX_ROWS,
    ) -> None:
        self.session_id = session_id
        self.read = read
        self.encode = encode
        self.subscribers: list[Subscriber] = []
        self.last = -1  # the newest frame index sent
        self.ticks = 0
        self.max_rows = max_rows
        self.skipped = 0  # rows not sent because a tick came late (the server was busy)
        self._sent: deque[Row] = deque(maxlen=history)

    def tick(self) -> None:
        """Read the runtime once and hand every subscriber this tick's message."""
        self.last, head, rows = self.read(self.session_id, self.last)
        self.ticks += 1
        if len(rows) > self.max_rows:  # late: the newest only, or big messages feed back
            self.skipped += len(rows) - self.max_rows
            rows = rows[-self.max_rows :]
        joining = [s for s in self.subscribers if not s.joined]
        others = [s for s in self.subscribers if s.joined]
        if joining and self._sent:  # a late joiner's first message: what was sent so far
            self._offer(joining, {**head, "frames": [*self._sent, *rows]})
            joining = []
        self._sent.extend(rows)
        if others or joining:
            self._offer(others + joining, {**head, "frames": rows})

    def _offer(self, to: list[Subscriber], message: dict[str, Any]) -> None:
        text = self.encode(message)  # once for all of ``to``
        for s in to:
            s.joined = True
            s.offer(text)

    def end(self) -> None:
        for s in self.subscribers:
            s.offer(None)


class Broadcasts:
    """The server's broadcasters, one per watched session (``app.state.broadcasts``).

    ``sleep`` is injectable: the tests drive the ticks themselves.
    """

    def __init__(
        self,
        read: Read,
        *,
        period: float = PERIOD_S,
        queue: int = QUEUE,
        encode: Callable[[Any], str] = encode_json,
        sleep: Callable[[float], Awaitable[Any]] = asyncio.sleep,
    ) -> None:
        self.read, self.period, self.queue = read, period, queue
        self.encode, self.sleep = encode, sleep
        self._live: dict[int, tuple[Broadcaster, asyncio.Task[None]]] = {}

    def active(self) -> dict[int, Broadcaster]:
        """The running broadcasters by session id."""
        return {sid: b for sid, (b, task) in self._live.items() if not task.done()}

    @contextlib.asynccontextmanager
    async def subscribe(self, session_id: int) -> AsyncIterator[Subscriber]:
        """A subscriber of the session's broadcaster (started if none runs) until exit."""
        loop = asyncio.get_running_loop()
        found = self._live.get(session_id)
        if found is None or found[1].done() or found[1].get_loop() is not loop:
            b = Broadcaster(session_id, self.read, self.encode)
            found = (b, loop.create_task(self._run(b), name=f"stream-{session_id}"))
            self._live[session_id] = found
        b, task = found
        sub = Subscriber(self.queue)
        b.subscribers.append(sub)
        try:
            yield sub
        finally:
            b.subscribers.remove(sub)
            if not b.subscribers:
                task.cancel()
                if self._live.get(session_id) == found:
                    del self._live[session_id]

    async def _run(self, b: Broadcaster) -> None:
        try:
            while b.subscribers:
                b.tick()
                await self.sleep(self.period)
        except Exception:
            log.exception("the stream of session %s ended", b.session_id)
            b.end()
        finally:
            found = self._live.get(b.session_id)
            if found is not None and found[0] is b:
                del self._live[b.session_id]


async def pump(sub: Subscriber, send_text: Callable[[str], Awaitable[Any]]) -> None:
    """Send ``sub``'s messages until its broadcaster ends (then return)."""
    while True:
        text = await sub.get()
        if text is None:
            return
        await send_text(text)
