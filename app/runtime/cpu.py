"""Which CPU the 1 kHz control loops run on (``EXOREHAB_RT_CPU``).

Measured on this 2-core VM (``exorehab bench --only runtime``, README): the loop's
worst cycles come from sharing a core with the server's threads and with disk syncs
(a bare ``SCHED_FIFO`` loop: 6 ms worst idle, 24 ms beside a 2 Hz fsync, 8 ms with the
fsync on the other core). So by default the control processes get the last CPU the
server may use, and ``exorehab serve`` moves itself (uvicorn, viser, the telemetry
writers, and every thread they start) onto the others: the usual ``isolcpus``-style
split of a real-time host, done with ``sched_setaffinity`` and no kernel options.

- ``auto`` (default): the last allowed CPU, when at least two are allowed; else none.
- ``off``: no pinning (the scheduler decides).
- an integer: that CPU (it must be one the server is allowed to use).

Several sessions share the real-time CPU: each loop works ~0.1 ms per 1 ms period.
Imports nothing from the project.
"""

from __future__ import annotations

import os

__all__ = ["allowed_cpus", "pin", "resolve_rt_cpu"]


def allowed_cpus() -> set[int]:
    """The CPUs this process may run on (all of them where affinity is unsupported)."""
    if hasattr(os, "sched_getaffinity"):
        return set(os.sched_getaffinity(0))
    return set(range(os.cpu_count() or 1))


def resolve_rt_cpu(setting: str, allowed: set[int] | None = None) -> int | None:
    """The control loops' CPU for ``setting`` (``auto`` | ``off`` | an index), or None.

    Raises ``ValueError`` naming the allowed CPUs for an index outside them.
    """
    cpus = allowed_cpus() if allowed is None else allowed
    value = setting.strip().lower()
    if value == "off" or not hasattr(os, "sched_setaffinity"):
        return None
    if value == "auto":
        return max(cpus) if len(cpus) >= 2 else None
    try:
        cpu = int(value)
    except ValueError:
        raise ValueError(
            f"EXOREHAB_RT_CPU must be auto, off or a CPU number, not {setting!r}"
        ) from None
    if cpu not in cpus:
        raise ValueError(f"EXOREHAB_RT_CPU={cpu} is not a CPU this server may use ({sorted(cpus)})")
    return cpu


def pin(cpus: set[int]) -> bool:
    """Restrict this process (and threads it starts later) to ``cpus``; False if refused."""
    if not cpus or not hasattr(os, "sched_setaffinity"):
        return False
    try:
        os.sched_setaffinity(0, cpus)
    except OSError:
        return False
    return True
