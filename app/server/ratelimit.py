"""Login rate limiting: sliding windows of failed attempts, per username and per address.

``LoginLimiter.blocked(username, address)`` is asked before a login is checked (so a
throttled attempt costs no password hashing); ``failed`` is told after each failure,
and ``succeeded`` forgets the username's failures (not the address's: one account's
success must not reset a guesser's budget for the others).

- A window is a deque of failure times (monotonic clock); entries older than
  ``window_s`` fall out. When a key holds ``limit`` failures it is blocked until the
  oldest of them leaves the window: that wait is the 429's ``Retry-After``.
- In memory, in the one server process: the server runs one worker (each worker would
  start its own robot loop), so one process sees every attempt. A restart forgets the
  windows, which costs an attacker a restart per ``limit`` guesses.
- The number of keys is bounded (``max_keys``): when full, the stalest key is dropped,
  so random usernames cannot grow the memory without bound.

Imports nothing from the project.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["LoginLimiter", "SlidingWindow"]


class SlidingWindow:
    """At most ``limit`` events per ``window_s`` seconds, per key."""

    def __init__(
        self,
        limit: int,
        window_s: float,
        *,
        clock: Callable[[], float] = time.monotonic,
        max_keys: int = 10_000,
    ) -> None:
        if limit < 1 or window_s <= 0:
            raise ValueError("a window needs limit >= 1 and window_s > 0")
        self.limit, self.window_s, self.clock, self.max_keys = limit, window_s, clock, max_keys
        self._events: OrderedDict[str, deque[float]] = OrderedDict()

    def _live(self, key: str, now: float) -> deque[float] | None:
        events = self._events.get(key)
        if events is None:
            return None
        while events and events[0] <= now - self.window_s:
            events.popleft()
        if not events:
            del self._events[key]
            return None
        return events

    def retry_after(self, key: str) -> float:
        """Seconds until ``key`` may try again; 0 when it is not blocked."""
        now = self.clock()
        events = self._live(key, now)
        if events is None or len(events) < self.limit:
            return 0.0
        return max(0.0, events[-self.limit] + self.window_s - now)

    def hit(self, key: str) -> None:
        now = self.clock()
        events = self._live(key, now)
        if events is None:
            events = self._events[key] = deque(maxlen=self.limit)
            while len(self._events) > self.max_keys:
                self._events.popitem(last=False)
        self._events.move_to_end(key)
        events.append(now)

    def forget(self, key: str) -> None:
        self._events.pop(key, None)


@dataclass(frozen=True)
class Throttled:
    scope: str  # "username" or "address"
    retry_after_s: int  # whole seconds, rounded up (the Retry-After header)


class LoginLimiter:
    """Failed logins: ``per_user`` per username and ``per_address`` per client address."""

    def __init__(
        self,
        per_user: int,
        per_address: int,
        window_s: float,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.users = SlidingWindow(per_user, window_s, clock=clock)
        self.addresses = SlidingWindow(per_address, window_s, clock=clock)
        self._lock = threading.Lock()  # sync endpoints run in a thread pool

    def blocked(self, username: str, address: str) -> Throttled | None:
        with self._lock:
            waits = [
                ("username", self.users.retry_after(username.casefold())),
                ("address", self.addresses.retry_after(address)),
            ]
        scope, wait = max(waits, key=lambda w: w[1])
        if wait <= 0:
            return None
        return Throttled(scope, max(1, math.ceil(wait)))

    def failed(self, username: str, address: str) -> None:
        with self._lock:
            self.users.hit(username.casefold())
            self.addresses.hit(address)

    def succeeded(self, username: str) -> None:
        with self._lock:
            self.users.forget(username.casefold())
