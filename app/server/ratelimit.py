"""Sign-in throttling that cannot be turned against a user (OWASP's Authentication and
Credential Stuffing cheat sheets).

Three rules, all in :class:`LoginLimiter`, all on an injected monotonic ``clock``:

1. **Progressive delays per account and address.** Failures are counted per pair
   (normalised account name, client address). After ``free_failures`` of them, the
   next attempt *from that pair* must wait ``2^(failures − free_failures)`` s after the
   last failure (1, 2, 4, … s), capped at ``max_delay_s``. A success from the pair
   forgets its failures; so does ``memory_s`` without a failure.
2. **A cap per address over all accounts** (password spraying): ``per_address``
   failures within ``address_window_s`` block the address for every account, except
   for an account that has signed in successfully *from that address* within
   ``memory_s`` (a ward behind one NAT keeps its nurses signed in while one machine
   there guesses).
3. **No lockout of the right password from a client that has not failed.** Nothing is
   counted per account alone: failures against an account from other addresses never
   delay this address. A *distributed* attack on one account (many addresses, a few
   guesses each) is therefore slowed per address only (each gets ``free_failures``,
   then the doubling delays); it is detected, not throttled: when one account collects
   ``account_alert`` failures within ``memory_s`` from all addresses together,
   :meth:`failed` says so once (the login route audits ``auth.account_attacked``).
   The defence against it is the password policy; locking the account would hand
   every attacker a way to lock out the clinic's users.

A throttled attempt is refused before any password is checked (no hashing cost), and
is not counted: hammering during a delay neither extends it nor costs the audit a row.

In memory, in the one server process (the server runs one worker: each would start
its own robot loop). A restart forgets the counts. The number of keys is bounded
(``max_keys``, the stalest dropped first), so random names cannot grow the memory.

Imports nothing from the project: the caller normalises the account name
(``app.server.security.normalise_username``) and resolves the client address (the
trusted proxy's ``X-Forwarded-For`` only, ``app.server.app``).
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

__all__ = ["Failure", "LoginLimiter", "LoginPolicy", "SlidingWindow", "Throttled"]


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
        self._events: OrderedDict[Hashable, deque[float]] = OrderedDict()

    def _live(self, key: Hashable, now: float) -> deque[float] | None:
        events = self._events.get(key)
        if events is None:
            return None
        while events and events[0] <= now - self.window_s:
            events.popleft()
        if not events:
            del self._events[key]
            return None
        return events

    def retry_after(self, key: Hashable) -> float:
        """Seconds until ``key`` may try again; 0 when it is not blocked."""
        now = self.clock()
        events = self._live(key, now)
        if events is None or len(events) < self.limit:
            return 0.0
        return max(0.0, events[-self.limit] + self.window_s - now)

    def hit(self, key: Hashable) -> None:
        now = self.clock()
        events = self._live(key, now)
        if events is None:
            events = self._events[key] = deque(maxlen=self.limit)
            while len(self._events) > self.max_keys:
                self._events.popitem(last=False)
        self._events.move_to_end(key)
        events.append(now)

    def forget(self, key: Hashable) -> None:
        self._events.pop(key, None)


@dataclass(frozen=True)
class LoginPolicy:
    """The numbers of the three rules (the ``EXOREHAB_LOGIN_*`` settings)."""

    free_failures: int = 5
    max_delay_s: float = 900.0
    memory_s: float = 24 * 3600.0
    per_address: int = 20
    address_window_s: float = 60.0
    account_alert: int = 50

    @classmethod
    def from_settings(cls, settings: Any) -> LoginPolicy:
        return cls(
            free_failures=settings.login_max_failures,
            max_delay_s=settings.login_max_delay_s,
            memory_s=settings.login_memory_s,
            per_address=settings.login_max_failures_per_ip,
            address_window_s=settings.login_window_s,
            account_alert=settings.login_account_alert,
        )


@dataclass(frozen=True)
class Throttled:
    scope: str  # "account" (this account from this address) or "address"
    retry_after_s: int  # whole seconds, rounded up (the Retry-After header)


@dataclass(frozen=True)
class Failure:
    """What one failure started: a delay (``throttled``) and/or an alert for the account."""

    failures: int  # of this (account, address) pair, this one included
    throttled: Throttled | None
    account_alert: bool


@dataclass
class _Pair:
    failures: int
    last: float  # clock time of the last failure


class LoginLimiter:
    """The three rules of the module docstring; thread-safe (sync routes run in a pool)."""

    def __init__(
        self,
        policy: LoginPolicy | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        max_keys: int = 50_000,
    ) -> None:
        self.policy = p = policy or LoginPolicy()
        if p.free_failures < 1 or p.max_delay_s < 1 or p.memory_s <= 0:
            raise ValueError("a login policy needs free_failures >= 1, max_delay_s >= 1")
        self.clock, self.max_keys = clock, max_keys
        self._pairs: OrderedDict[tuple[str, str], _Pair] = OrderedDict()
        self._known: OrderedDict[tuple[str, str], float] = OrderedDict()  # last success
        self.addresses = SlidingWindow(p.per_address, p.address_window_s, clock=clock)
        self.accounts = SlidingWindow(p.account_alert, p.memory_s, clock=clock)
        self._lock = threading.Lock()

    def delay_after(self, failures: int) -> float:
        """The wait [s] after the last of ``failures`` failures of one pair (0: none)."""
        extra = failures - self.policy.free_failures
        if extra < 0:
            return 0.0
        return float(min(self.policy.max_delay_s, 2.0 ** min(extra, 62)))

    def _pair(self, key: tuple[str, str], now: float) -> _Pair | None:
        pair = self._pairs.get(key)
        if pair is not None and now - pair.last >= self.policy.memory_s:
            del self._pairs[key]
            return None
        return pair

    def _pair_wait(self, key: tuple[str, str], now: float) -> float:
        pair = self._pair(key, now)
        if pair is None:
            return 0.0
        return max(0.0, pair.last + self.delay_after(pair.failures) - now)

    def _is_known(self, key: tuple[str, str], now: float) -> bool:
        at = self._known.get(key)
        if at is not None and now - at >= self.policy.memory_s:
            del self._known[key]
            return False
        return at is not None

    def blocked(self, account: str, address: str) -> Throttled | None:
        """Must this attempt wait? Asked before the password is checked."""
        key = (account, address)
        with self._lock:
            now = self.clock()
            waits = [("account", self._pair_wait(key, now))]
            if not self._is_known(key, now):
                waits.append(("address", self.addresses.retry_after(address)))
        scope, wait = max(waits, key=lambda w: w[1])
        if wait <= 0:
            return None
        return Throttled(scope, max(1, math.ceil(wait)))

    def failed(self, account: str, address: str) -> Failure:
        """Count a failed attempt (one that was not throttled)."""
        key = (account, address)
        with self._lock:
            now = self.clock()
            pair = self._pair(key, now)
            if pair is None:
                pair = self._pairs[key] = _Pair(0, now)
                while len(self._pairs) > self.max_keys:
                    self._pairs.popitem(last=False)
            self._pairs.move_to_end(key)
            pair.failures += 1
            pair.last = now
            was_full = self.accounts.retry_after(account) > 0
            self.accounts.hit(account)
            alert = not was_full and self.accounts.retry_after(account) > 0
            self.addresses.hit(address)
            waits = [("account", self.delay_after(pair.failures))]
            if not self._is_known(key, now):
                waits.append(("address", self.addresses.retry_after(address)))
        scope, wait = max(waits, key=lambda w: w[1])
        throttled = Throttled(scope, max(1, math.ceil(wait))) if wait > 0 else None
        return Failure(pair.failures, throttled, alert)

    def succeeded(self, account: str, address: str) -> None:
        """A right password from the pair: forget its failures, remember it as known."""
        key = (account, address)
        with self._lock:
            self._pairs.pop(key, None)
            self._known[key] = self.clock()
            self._known.move_to_end(key)
            while len(self._known) > self.max_keys:
                self._known.popitem(last=False)
