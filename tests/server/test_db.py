"""Database: migrations up/down/up, models agree with them, SQLite pragmas, append-only audit."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import delete, inspect, select, text, update
from sqlalchemy.exc import DBAPIError

from app.server import audit, migrate
from app.server.db import make_engine, make_sessionmaker
from app.server.models import AuditAppendOnly, AuditEntry, Base, User

from .conftest import PG_URL

TABLES = {"users", "patients", "exercises", "sessions", "session_events", "audit", "assessments"}


def _tables(url: str) -> set[str]:
    engine = make_engine(url)
    try:
        return set(inspect(engine).get_table_names()) - {"alembic_version"}
    finally:
        engine.dispose()


def test_postgresql_is_exercised_when_configured():
    if not PG_URL:
        pytest.skip("EXOREHAB_TEST_PG_URL is not set: the server tests ran on SQLite only")
    assert PG_URL.startswith("postgresql")


def test_migrations_go_up_down_and_up_again(database_url):
    assert _tables(database_url) == set()
    migrate.upgrade(database_url)
    assert _tables(database_url) == TABLES
    migrate.upgrade(database_url)  # idempotent at head
    migrate.downgrade(database_url, "base")
    assert _tables(database_url) == set()
    migrate.upgrade(database_url)
    assert _tables(database_url) == TABLES
    engine = make_engine(database_url)
    with engine.connect() as conn:
        assert migrate.current(conn) == migrate.head() == "0008"
    engine.dispose()


def test_models_match_the_migrated_schema(database_url):
    migrate.upgrade(database_url)
    engine = make_engine(database_url)
    with engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []
    engine.dispose()


def test_sqlite_runs_in_wal_mode_with_foreign_keys(tmp_path):
    url = f"sqlite:///{tmp_path / 'x.db'}"
    migrate.upgrade(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        with pytest.raises(DBAPIError, match="FOREIGN KEY"):
            conn.execute(
                text("INSERT INTO audit (t, user_id, action) VALUES (:t, 999, 'x')"),
                {"t": datetime.now(UTC).isoformat()},
            )
        conn.rollback()
        conn.execute(
            text(
                "INSERT INTO users (username, username_key, password_hash, role, created_at) "
                "VALUES ('u', 'u', 'h', 'admin', '2025-01-01 00:00:00')"
            )
        )
        conn.commit()
        wal = tmp_path / "x.db-wal"
        assert wal.exists() and wal.stat().st_size > 0  # the commit went to the write-ahead log
    engine.dispose()


@pytest.fixture
def db(database_url):
    migrate.upgrade(database_url)
    engine = make_engine(database_url)
    yield engine
    engine.dispose()


def test_times_come_back_aware_utc(db):
    t = datetime(2025, 3, 1, 12, 0, tzinfo=timezone(timedelta(hours=2)))
    with make_sessionmaker(db)() as s:
        entry = audit.record(s, None, "test.time")
        entry.t = t
        s.commit()
        s.expunge_all()
        back = s.scalars(select(AuditEntry)).one().t
    assert back.tzinfo is not None and back.utcoffset() == timedelta(0)
    assert back == t  # the same instant, in UTC


def test_the_orm_refuses_to_update_or_delete_audit_entries(db):
    factory = make_sessionmaker(db)
    with factory() as s:
        s.add(User(username="u1", password_hash="x", role="admin"))
        s.flush()
        audit.record(s, None, "test.first", "thing:1", {"a": 1})
        s.commit()
    with factory() as s:
        entry = s.scalars(select(AuditEntry)).one()
        entry.action = "test.rewritten"
        with pytest.raises(AuditAppendOnly, match="append-only"):
            s.commit()
    with factory() as s:
        s.delete(s.scalars(select(AuditEntry)).one())
        with pytest.raises(AuditAppendOnly):
            s.commit()
    with factory() as s:
        with pytest.raises(AuditAppendOnly):
            s.execute(update(AuditEntry).values(action="bulk"))
        with pytest.raises(AuditAppendOnly):
            s.execute(delete(AuditEntry))
        s.rollback()
        assert [(e.action, e.target) for e in s.scalars(select(AuditEntry))] == [
            ("test.first", "thing:1")
        ]


def test_the_database_refuses_to_update_or_delete_audit_rows(db):
    with make_sessionmaker(db)() as s:
        audit.record(s, None, "test.first")
        s.commit()
    for statement in ("UPDATE audit SET action = 'x'", "DELETE FROM audit"):
        with db.connect() as conn, pytest.raises(DBAPIError, match="append-only"):
            conn.execute(text(statement))
    if db.dialect.name == "postgresql":
        with db.connect() as conn, pytest.raises(DBAPIError, match="append-only"):
            conn.execute(text("TRUNCATE audit"))
    with db.connect() as conn:
        assert conn.execute(text("SELECT action FROM audit")).scalars().all() == ["test.first"]


def test_the_migration_engine_makes_sqlite_ddl_transactional(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'x.db'}", transactional_ddl=True)
    try:
        with pytest.raises(RuntimeError), engine.begin() as conn:
            conn.exec_driver_sql("CREATE TABLE half_done (id INTEGER)")
            raise RuntimeError("a revision fails half-way")
        assert "half_done" not in inspect(engine).get_table_names()  # rolled back whole
    finally:
        engine.dispose()


def test_the_pool_holds_a_connection_for_every_request_thread(database_url, tmp_path) -> None:
    """40 request threads (anyio's default) and the runtime's sync thread may each hold a
    connection at once: none of them waits for one (the soak bench saw 30 s waits)."""
    import contextlib

    from app.server.db import make_engine

    engine = make_engine(database_url, pool_timeout=1)
    try:
        with contextlib.ExitStack() as stack:
            for _ in range(41):
                stack.enter_context(engine.connect())
    finally:
        engine.dispose()
