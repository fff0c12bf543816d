"""Alembic environment: the app's metadata, and the connection or URL the caller gives.

``app.server.migrate`` builds the Config in code (no ``alembic.ini``), so this works
from an installed package. It passes an open connection in
``config.attributes["connection"]``; the ``alembic`` command line can instead set
``sqlalchemy.url`` (``alembic -x url=...`` is not needed).
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection

from app.server.db import make_engine
from app.server.models import Base

config = context.config
target_metadata = Base.metadata


def _run(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=True,  # SQLite cannot ALTER most things: later revisions copy tables
        compare_type=True,
        # SQLite too: migrate's engine (make_engine(transactional_ddl=True)) makes its
        # DDL transactional, so a failed revision leaves the database as it was.
        transactional_ddl=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    url = config.get_main_option("sqlalchemy.url")
    if not url:
        raise RuntimeError("no connection and no sqlalchemy.url: use app.server.migrate")
    engine = make_engine(url, transactional_ddl=True)
    try:
        with engine.connect() as conn:
            _run(conn)
    finally:
        engine.dispose()


if context.is_offline_mode():
    raise RuntimeError("offline (SQL script) migrations are not supported")
run_online()
