"""Which CPU the 1 kHz control loops run on (``EXOREHAB_RT_CPU``).

With ``auto`` the control processes get the last CPU the server may use, and
``exorehab serve`` moves itself (uvicorn, viser, the telemetry writers, and every thread
they start) onto the others: the usual split of a real-time host, done with
``sched_setaffinity``. It pays on a host whose real-time CPU is also kept free of other
work (``isolcpus``/``nohz_full``, IRQ affinity). On this 2-core VM it did not: the same
``exorehab bench --only runtime`` with ``off`` and ``auto`` back to back gave an idle
worst cycle of 6.4 vs 6.1 ms and, loaded, 17.4 vs 9.8 ms, both runs tripping the
deadline policy (README) — the hypervisor's stalls dominate. So ``off`` is the default.

- ``off`` (default): no pinning (the scheduler decides).
- ``auto``: the last allowed CPU, when at least two are allowed; else none.
- an integer: that CPU (it must be one the server is allowed to use).

Several sessions share the real-time CPU(s). **How many at once**
(``EXOREHAB_MAX_REALTIME_SESSIONS``, :func:`realtime_capacity`): a real-time session on
the simulated arm took 44 % of a CPU on this 2-core VM (its control process's CPU time
over 10 s of a running session: the loop's own work, ~0.25 ms, and the 0.2 ms spin of
:class:`DeadlinePacer` in each 1 ms period), so :data:`RT_SESSION_CPU` is 0.5. ``auto``
keeps one CPU for the web server, the runtime supervisor and the system and fills the
others at that share: 2 sessions on 2 CPUs, 14 on 8. At SCHED_FIFO the loops run before
every ordinary thread; asked for more CPU than there is, they starve the supervisor's
heartbeats and e-stop listener (the soak bench's 5 sessions on 2 CPUs: three sessions
faulted together, "heartbeat lost"). Hardware sessions count as one each too.
Imports nothing from the project.
"""

from __future__ import annotations

import os

__all__ = ["RT_SESSION_CPU", "allowed_cpus", "pin", "realtime_capacity", "resolve_rt_cpu"]

RT_SESSION_CPU = 0.5
"""The CPU share one real-time session is counted at (module docstring: measured 0.44)."""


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


def realtime_capacity(setting: str, allowed: set[int] | None = None) -> int:
    """Real-time sessions live at once for ``setting`` (``auto`` or a count ≥ 1).

    ``auto``: one CPU kept for everything else, the rest at :data:`RT_SESSION_CPU` each,
    at least one session. Raises ``ValueError`` in words for anything else.
    """
    value = setting.strip().lower()
    if value == "auto":
        cpus = len(allowed_cpus() if allowed is None else allowed)
        return max(1, int((cpus - 1) / RT_SESSION_CPU))
    try:
        count = int(value)
    except ValueError:
        count = 0
    if count < 1 or not value.isascii() or not value.isdigit():
        raise ValueError(
            f"EXOREHAB_MAX_REALTIME_SESSIONS must be auto or a whole number ≥ 1, not {setting!r}"
        )
    return count


def pin(cpus: set[int]) -> bool:
    """Restrict this process (and threads it starts later) to ``cpus``; False if refused."""
    if not cpus or not hasattr(os, "sched_setaffinity"):
        return False
    try:
        os.sched_setaffinity(0, cpus)
    except OSError:
        return False
    return True
