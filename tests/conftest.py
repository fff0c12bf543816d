"""Fixtures shared by more than one test package."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest


@pytest.fixture
def cheap_hashing(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """argon2 at its lowest cost: these tests count attempts, not hashing strength."""
    from argon2 import PasswordHasher

    from app.server import security

    monkeypatch.setattr(
        security, "_hasher", PasswordHasher(time_cost=1, memory_cost=8, parallelism=1)
    )
    security._dummy_hash.cache_clear()
    yield
    security._dummy_hash.cache_clear()


ASSESS_Q0 = (0.0, 20.0, 0.0, 60.0, 0.0, 0.0, 0.0)
"""[deg] where the simulated patient's arm starts in the assessment tests."""


@pytest.fixture
def patient_plant() -> Any:
    """A factory for the simulated arm carrying a simulated patient whose joint-torque
    model (``plant.human``: voluntary motion, relaxed, isometric push) is ``motion``:
    ``patient_plant(motion, config=None, profile=None) -> SimulatedPlant`` (its
    ``robot`` is the device model for that patient; the arm starts at
    :data:`ASSESS_Q0`; ``config`` defaults to ``SimConfig(dt=1e-3)``)."""
    import numpy as np

    from plant import PatientProfile, SimConfig, SimulatedPlant, load_robot

    def make(motion: Any, config: Any = None, profile: Any = None) -> Any:
        patient = profile or PatientProfile()
        robot = load_robot("ets-marse", patient)
        q0 = np.radians(ASSESS_Q0)
        plant = SimulatedPlant(robot, config or SimConfig(dt=1e-3), patient, q0=q0)
        assert plant.human is not None
        plant.human.motion = motion
        return plant

    return make


def pytest_report_header(config: pytest.Config) -> str:
    """What the real-time tests ran on: the real-time sessions' figures depend on
    whether the control processes get SCHED_FIFO (a loaded run without it misses many
    more periods: measured 165-191 a second over the link, against 23-37 with it)."""
    return f"exorehab real-time: {realtime_report()}"


def pytest_terminal_summary(terminalreporter: Any) -> None:
    terminalreporter.write_line(f"exorehab real-time: {realtime_report()}")


def realtime_report() -> str:
    """SCHED_FIFO granted or refused here (asked in a child process), and the CPUs."""
    import subprocess
    import sys

    from app.runtime.cpu import allowed_cpus

    probe = "from plant.link import realtime_priority\nwith realtime_priority() as g: print(g)"
    try:
        out = subprocess.run(
            [sys.executable, "-c", probe], capture_output=True, text=True, timeout=30
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError) as e:
        out = f"unknown ({type(e).__name__})"
    fifo = {"True": "SCHED_FIFO granted", "False": "SCHED_FIFO refused"}.get(out, out)
    return f"{fifo}; CPUs {sorted(allowed_cpus())}"
