"""Fixtures of the UI tests: the app (no control runtime) on a fresh SQLite file."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.server import Settings, create_app

ROOT = Path(__file__).resolve().parents[2]
STATIC = ROOT / "static"


@pytest.fixture(autouse=True)
def _no_exorehab_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """The machine's EXOREHAB_* variables must not leak into the settings under test."""
    for name in list(os.environ):
        if name.startswith("EXOREHAB_"):
            monkeypatch.delenv(name)


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(data_dir=tmp_path / "data")


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings, runtime=None)) as c:
        yield c
