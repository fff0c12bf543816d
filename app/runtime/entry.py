"""The control process's spawn target, importable without the control stack.

The supervisor hands ``multiprocessing`` a function to run in each new control
process; referencing ``app.runtime.worker.main`` directly would import the whole control
and plant stack (Pinocchio, numba) into the supervisor itself, which needs none of it.
"""

from __future__ import annotations

from typing import Any


def control_process(*args: Any) -> None:
    from .worker import main

    main(*args)
