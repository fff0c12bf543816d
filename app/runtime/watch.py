"""Liveness on an injected clock: one watchdog for every heartbeat in the runtime.

- the control process watches the supervisor (``hb`` every 100 ms, timeout 0.5 s);
- the supervisor watches the web process (``hb`` every 0.5 s, timeout
  ``EXOREHAB_WEB_TIMEOUT_S``, default 2 s: a web process that *stalls* for less faults
  nothing, one that is silent longer, or gone, gets a protective stop).

``now`` is a callable returning seconds (``time.monotonic`` in production, a fake
clock in tests), so the logic is tested without waiting on the wall clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["Watchdog"]


class Watchdog:
    """Expires when no :meth:`feed` came for more than ``timeout`` seconds."""

    def __init__(self, timeout: float, now: Callable[[], float] = time.monotonic) -> None:
        if not timeout > 0:
            raise ValueError(f"a watchdog timeout must be > 0 s, got {timeout!r}")
        self.timeout, self.now = timeout, now
        self.last = now()
        self.closed = False  # the other side is gone for sure (end of stream)

    def feed(self) -> None:
        self.last = self.now()

    def close(self) -> None:
        """The other side hung up: expired at once, whatever the clock says."""
        self.closed = True

    def silent_for(self) -> float:
        return self.now() - self.last

    @property
    def expired(self) -> bool:
        return self.closed or self.silent_for() > self.timeout
