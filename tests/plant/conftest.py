from __future__ import annotations

import numpy as np
import pytest

from plant import PatientProfile, Robot, load_robot

PATIENT = PatientProfile(height_m=1.75, mass_kg=75.0)


@pytest.fixture(scope="session")
def ets() -> Robot:
    return load_robot("ets-marse")


@pytest.fixture(scope="session")
def ets_patient(ets: Robot) -> Robot:
    """The ETS-MARSE carrying the default patient's arm (what the plant integrates)."""
    from plant import human_loads

    return ets.with_loads(human_loads(ets.meta["params"], PATIENT))  # type: ignore[arg-type]


@pytest.fixture(scope="session")
def consistent() -> Robot:
    return load_robot("two-link-seed-consistent")


@pytest.fixture(scope="session")
def printed() -> Robot:
    return load_robot("two-link-seed-printed")


def random_q(robot: Robot, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(robot.lower, robot.upper)
