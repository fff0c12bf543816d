"""Database engine and sessions (SQLAlchemy 2).

- SQLite (the embedded default): WAL journal, foreign keys on and a busy timeout, set
  on every new connection by an event listener. WAL lets the dashboard read while a
  session writes; ``synchronous`` stays at SQLite's default (FULL), so a committed
  row survives a power cut.
- PostgreSQL: selected by URL, ``postgresql+psycopg://user:password@host/db``.

Statement parameters are hidden from SQLAlchemy's error messages
(``hide_parameters``): they may hold patient data, and error messages reach logs.

Imports nothing from the project.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any

from fastapi import Depends, Request
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

__all__ = ["SessionDep", "get_session", "is_sqlite", "make_engine", "make_sessionmaker"]

SQLITE_BUSY_TIMEOUT_MS = 5000
"""How long a writer waits for another writer's lock before failing [ms]."""


POOL_SIZE = 10
POOL_OVERFLOW = 35  # 45 in all: 40 request threads, the runtime's sync thread, headroom


def is_sqlite(url: str) -> bool:
    return make_url(url).get_backend_name() == "sqlite"


def make_engine(url: str, *, transactional_ddl: bool = False, **kwargs: Any) -> Engine:
    """An engine for ``url``, with the per-connection SQLite settings when it is SQLite.

    ``transactional_ddl`` (for migrations): on SQLite, take over transaction control
    from the driver and ``BEGIN IMMEDIATE`` at the start of each transaction, so that
    a migration's DDL commits or rolls back as one, under the write lock. PostgreSQL's
    DDL is transactional already. The app's own engine keeps the driver's default,
    which begins only at the first write and so never has to upgrade a read lock.
    """
    # One connection for each thread that may hold one at once: FastAPI runs sync
    # endpoints in a pool of 40 threads (anyio's default), and the runtime's events are
    # stored from a thread of their own. With SQLAlchemy's default (5 + 10 overflow) the
    # soak bench's flood (200 streams, 50 REST/s) left requests waiting 30 s for a
    # connection and failed with a TimeoutError. The pool only grows when used.
    database = make_url(url).database
    if not is_sqlite(url) or database not in (None, "", ":memory:"):  # a queue pool
        kwargs.setdefault("pool_size", POOL_SIZE)
        kwargs.setdefault("max_overflow", POOL_OVERFLOW)
    if is_sqlite(url):
        # FastAPI runs sync endpoints in a thread pool: connections move between threads.
        kwargs.setdefault("connect_args", {"check_same_thread": False})
        engine = create_engine(url, hide_parameters=True, **kwargs)
        event.listen(engine, "connect", _sqlite_on_connect)
        if transactional_ddl:
            event.listen(engine, "connect", _sqlite_manual_transactions)
            event.listen(engine, "connect", _sqlite_foreign_keys_off)
            event.listen(engine, "begin", _sqlite_begin_immediate)
        return engine
    return create_engine(url, hide_parameters=True, pool_pre_ping=True, **kwargs)


def _sqlite_on_connect(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    finally:
        cursor.close()


def _sqlite_foreign_keys_off(dbapi_connection: Any, _record: Any) -> None:
    """Migrations only: SQLite's batch mode copies tables, and enforcing foreign keys
    while a referenced table is dropped and re-created would fail on a database that
    holds data. ``migrate`` checks every key (``PRAGMA foreign_key_check``) before it
    commits instead. (The pragma is a no-op inside a transaction: it runs at connect.)"""
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA foreign_keys=OFF")
    finally:
        cursor.close()


def _sqlite_manual_transactions(dbapi_connection: Any, _record: Any) -> None:
    dbapi_connection.isolation_level = None  # the driver no longer BEGINs by itself


def _sqlite_begin_immediate(conn: Any) -> None:
    conn.exec_driver_sql("BEGIN IMMEDIATE")


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def get_session(request: Request) -> Iterator[Session]:
    """One ORM session per request, from the factory the app's lifespan created."""
    factory: sessionmaker[Session] = request.app.state.sessionmaker
    with factory() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_session)]
