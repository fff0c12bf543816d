"""Schema migrations applied in code (Alembic), so they work from an installed package.

``upgrade(url)`` is what the server's lifespan and ``exorehab admin create`` call;
``downgrade`` and ``current``/``head`` serve tests and the readiness probe. The Config
is built here, with ``script_location`` pointing at this package's ``migrations``
directory: no ``alembic.ini`` is needed.

Imports ``db`` only.
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, inspect, text

from .db import make_engine

__all__ = ["MIGRATIONS_DIR", "alembic_config", "current", "downgrade", "head", "upgrade"]

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"


def alembic_config(url: str | None = None) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    if url is not None:
        cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))  # configparser escaping
    return cfg


def _run(url: str, action: str, revision: str) -> None:
    engine = make_engine(url, transactional_ddl=True)
    try:
        with engine.begin() as conn:
            cfg = alembic_config()
            cfg.attributes["connection"] = conn
            getattr(command, action)(cfg, revision)
            if conn.dialect.name == "sqlite":  # keys were not enforced while migrating
                broken = conn.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
                if broken:
                    raise RuntimeError(
                        f"migration {action} to {revision} would break foreign keys: "
                        f"{broken[:5]}; nothing was changed"
                    )
    finally:
        engine.dispose()


def upgrade(url: str, revision: str = "head") -> None:
    """Bring the database at ``url`` up to ``revision`` (idempotent at head)."""
    _run(url, "upgrade", revision)


def downgrade(url: str, revision: str = "base") -> None:
    _run(url, "downgrade", revision)


def head() -> str | None:
    """The newest revision shipped with this package."""
    return ScriptDirectory.from_config(alembic_config()).get_current_head()


def current(conn: Connection) -> str | None:
    """The revision the connected database is at (``None`` before the first upgrade).

    Read directly (Alembic's MigrationContext would log at INFO on every probe).
    """
    if not inspect(conn).has_table("alembic_version"):
        return None
    revisions = conn.execute(text("SELECT version_num FROM alembic_version")).scalars().all()
    return revisions[0] if len(revisions) == 1 else None
