"""Upgrade safety: a database made by the first schema, holding data, goes up to head
and back down one revision at a time, and its data survives every step.

Generic over the revision list (``REVISIONS``, read from the shipped migrations): with
only ``0001`` today the walk is short, and the moment a second revision lands it runs
that revision's upgrade and downgrade over real rows. A revision that drops or renames
a seeded column, or that loses rows, fails here; ``test_the_walk_bites`` shows it on a
deliberately lossy revision.
"""

from __future__ import annotations

import shutil
from datetime import UTC, datetime
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.script import ScriptDirectory
from sqlalchemy import MetaData, insert, select

from app.server import migrate
from app.server.db import make_engine, make_sessionmaker
from app.server.models import AuditEntry, Patient, TherapySession, User

T = datetime(2026, 1, 2, 3, 4, 5, 678901, tzinfo=UTC)
# Rows as the first schema (0001) defines them. They must stay written against 0001.
SEED: dict[str, list[dict]] = {
    "users": [
        {
            "id": 1,
            "username": "admin",
            "password_hash": "h1",
            "role": "admin",
            "active": True,
            "created_at": T,
        },
        {
            "id": 2,
            "username": "alice",
            "password_hash": "h2",
            "role": "therapist",
            "active": False,
            "created_at": T,
        },
    ],
    "patients": [
        {
            "id": 7,
            "code": "P-7",
            "height_m": 1.8,
            "mass_kg": 81.5,
            "arm_side": "right",
            "upper_arm_m": 0.31,
            "forearm_m": None,
            "rom_lower_deg": [-10.0] * 7,
            "rom_upper_deg": [10.0] * 7,
            "mas_level": 3,
            "notes": "n",
            "therapist_id": 2,
            "created_at": T,
            "updated_at": T,
        },
    ],
    "exercises": [
        {
            "id": 3,
            "slug": "reach",
            "name": "Reach",
            "kind": "joint",
            "builtin": True,
            "description": "",
            "definition": {"t": [0, 1]},
            "owner_id": None,
            "created_at": T,
        },
    ],
    "sessions": [
        {
            "id": 9,
            "patient_id": 7,
            "therapist_id": 2,
            "mode": "passive",
            "exercises": [{"exercise_id": 3, "repetitions": 2, "speed": 1.0}],
            "controller": "rbf-ftsmc-pp",
            "gains": {},
            "plant": {"kind": "sim"},
            "clock": "fast",
            "state": "completed",
            "fault": None,
            "exercise_index": 0,
            "repetition": 1,
            "progress": 1.0,
            "loop_health": {"missed_deadlines": 0},
            "created_at": T,
            "started_at": T,
            "ended_at": T,
            "metrics": {"iae": [0.5]},
            "telemetry_path": "telemetry/9.bin",
        },
    ],
    "audit": [
        {
            "id": 1,
            "t": T,
            "user_id": 1,
            "action": "user.create",
            "target": "user:2",
            "detail": {"role": "therapist"},
        },
    ],
}


def _revisions(script: ScriptDirectory) -> list[str]:
    return [r.revision for r in reversed(list(script.walk_revisions()))]


REVISIONS = _revisions(ScriptDirectory.from_config(migrate.alembic_config()))


def _migrate(url: str, cfg: Config, action: str, revision: str) -> None:
    engine = make_engine(url, transactional_ddl=True)
    try:
        with engine.begin() as conn:
            cfg.attributes["connection"] = conn
            getattr(command, action)(cfg, revision)
    finally:
        engine.dispose()


def _read(url: str) -> dict[str, list[dict]]:
    """Every seeded table as it is now (reflected: whatever the current revision says)."""
    engine = make_engine(url)
    try:
        meta = MetaData()
        meta.reflect(engine, only=list(SEED))
        with engine.connect() as conn:
            return {
                name: [
                    dict(r)
                    for r in conn.execute(
                        select(meta.tables[name]).order_by(meta.tables[name].c.id)
                    ).mappings()
                ]
                for name in SEED
            }
    finally:
        engine.dispose()


def _seeded_columns_intact(now: dict, first: dict) -> list[str]:
    problems = []
    for name, rows in first.items():
        if len(now[name]) != len(rows):
            problems.append(f"{name}: {len(rows)} rows became {len(now[name])}")
            continue
        for old, new in zip(rows, now[name], strict=True):
            for column in SEED[name][0]:
                if column not in new:
                    problems.append(f"{name}.{column}: the column is gone")
                elif new[column] != old[column]:
                    problems.append(f"{name}.{column}: {old[column]!r} became {new[column]!r}")
    return problems


def walk(url: str, cfg: Config, revisions: list[str]) -> list[str]:
    """Seed at the first revision, go up one step at a time, then down to the first.

    Returns the problems found (empty: the data survived every step).
    """
    _migrate(url, cfg, "upgrade", revisions[0])
    engine = make_engine(url)
    try:
        meta = MetaData()
        meta.reflect(engine)
        with engine.begin() as conn:
            for name, rows in SEED.items():
                conn.execute(insert(meta.tables[name]), rows)
    finally:
        engine.dispose()
    first = _read(url)
    problems = []
    for rev in revisions[1:]:
        _migrate(url, cfg, "upgrade", rev)
        problems += [f"up to {rev}: {p}" for p in _seeded_columns_intact(_read(url), first)]
    for rev in reversed(revisions[:-1]):
        _migrate(url, cfg, "downgrade", rev)
        now = _read(url)
        problems += [f"down to {rev}: {p}" for p in _seeded_columns_intact(now, first)]
    if _read(url) != first:  # back at the first revision: every column exactly as seeded
        problems.append(f"back at {revisions[0]}: the rows differ from the seeded ones")
    return problems


def test_the_revision_list_starts_at_the_first_schema():
    assert REVISIONS[0] == "0001" and REVISIONS[-1] == migrate.head()


def test_a_first_schema_database_with_data_goes_up_to_head_and_down_intact(
    backend, database_factory
):
    url = database_factory(backend)
    assert walk(url, migrate.alembic_config(), REVISIONS) == []
    # and at head the application reads every seeded row through its models
    migrate.upgrade(url)
    engine = make_engine(url)
    try:
        with make_sessionmaker(engine)() as s:
            assert [u.username for u in s.scalars(select(User).order_by(User.id))] == [
                "admin",
                "alice",
            ]
            patient = s.get(Patient, 7)
            assert patient is not None and patient.rom_upper_deg == [10.0] * 7
            session = s.get(TherapySession, 9)
            assert session is not None and session.started_at == T  # aware UTC, exact
            assert s.get(AuditEntry, 1) is not None
    finally:
        engine.dispose()


LOSSY = '''"""A deliberately lossy revision, for the self-test of the walk."""
from alembic import op

revision = "9999"
down_revision = "{head}"
branch_labels = None
depends_on = None


def upgrade():
    op.execute("UPDATE patients SET notes = ''")


def downgrade():
    pass
'''

COPYING = '''"""A revision that copies a referenced table (SQLite batch mode)."""
import sqlalchemy as sa
from alembic import op

revision = "9999"
down_revision = "{head}"
branch_labels = None
depends_on = None


def upgrade():
    with op.batch_alter_table("patients", recreate="always") as batch:
        batch.add_column(sa.Column("extra", sa.Text(), nullable=True))


def downgrade():
    with op.batch_alter_table("patients", recreate="always") as batch:
        batch.drop_column("extra")
'''


def _with_extra_revision(tmp_path: Path, text: str) -> tuple[Config, list[str]]:
    scripts = tmp_path / "migrations"
    shutil.copytree(migrate.MIGRATIONS_DIR, scripts, ignore=shutil.ignore_patterns("__pycache__"))
    (scripts / "versions" / "9999_extra.py").write_text(text.format(head=migrate.head()))
    cfg = Config()
    cfg.set_main_option("script_location", str(scripts))
    revisions = _revisions(ScriptDirectory.from_config(cfg))
    assert revisions[-1] == "9999"
    return cfg, revisions


def test_the_walk_bites(tmp_path, database_factory):
    """A revision that loses seeded data is caught going up and coming down."""
    cfg, revisions = _with_extra_revision(tmp_path, LOSSY)
    problems = walk(database_factory("sqlite"), cfg, revisions)
    assert "up to 9999: patients.notes: 'n' became ''" in problems
    assert f"down to {migrate.head()}: patients.notes: 'n' became ''" in problems


def test_a_table_copying_revision_keeps_sqlite_data(tmp_path, database_factory):
    cfg, revisions = _with_extra_revision(tmp_path, COPYING)
    assert walk(database_factory("sqlite"), cfg, revisions) == []
