"""Fixtures of the deployment tests: fresh, empty databases on demand, on every backend.

``new_database()`` makes a new empty database and returns its URL: a SQLite file in
``tmp_path``, or, on PostgreSQL (when ``EXOREHAB_TEST_PG_URL`` is set), a schema of its
own selected by ``search_path`` and dropped at the end of the test, as in
``tests/server/conftest.py``.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator

import pytest
from sqlalchemy import create_engine
from sqlalchemy.engine import make_url

PG_URL = os.environ.get("EXOREHAB_TEST_PG_URL", "")
BACKENDS = ["sqlite", "postgresql"] if PG_URL else ["sqlite"]

NewDatabase = Callable[..., str]


@pytest.fixture(autouse=True)
def _no_exorehab_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in list(os.environ):
        if name.startswith("EXOREHAB_") and name != "EXOREHAB_TEST_PG_URL":
            monkeypatch.delenv(name)


@pytest.fixture
def database_factory(tmp_path) -> Iterator[NewDatabase]:
    schemas: list[str] = []
    counter = iter(range(1_000_000))

    def new(backend: str) -> str:
        if backend == "sqlite":
            return f"sqlite:///{tmp_path / f'db{next(counter)}.sqlite'}"
        if not PG_URL:
            pytest.skip("EXOREHAB_TEST_PG_URL is not set")
        schema = f"test_{uuid.uuid4().hex[:16]}"
        engine = create_engine(PG_URL)
        try:
            with engine.begin() as conn:
                conn.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
        finally:
            engine.dispose()
        schemas.append(schema)
        url = make_url(PG_URL).update_query_dict({"options": f"-csearch_path={schema}"})
        return url.render_as_string(hide_password=False)

    yield new
    if schemas:
        engine = create_engine(PG_URL)
        try:
            with engine.begin() as conn:
                for schema in schemas:
                    conn.exec_driver_sql(f'DROP SCHEMA "{schema}" CASCADE')
        finally:
            engine.dispose()


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)
