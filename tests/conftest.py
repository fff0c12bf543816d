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
