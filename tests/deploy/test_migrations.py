"""Upgrade safety: a database made by the first schema, holding data, goes up to head
and back down one revision at a time, and its data survives every step.

Generic over the revision list (``REVISIONS``, read from the shipped migrations): every
revision's upgrade and downgrade runs over real rows. A revision that drops or renames
a seeded column, or that loses rows, fails here; ``test_the_walk_bites`` shows it on a
deliberately lossy revision.

Tables a later revision adds are seeded right after that revision's upgrade
(``LATER_SEED``), and their rows are checked at every step after it, up to head and
back down to it.
"""

from __future__ import annotations

import shutil
from datetime import UTC, datetime
from pathlib import Path

import pytest
from alembic import command
from alembic.config import Config
from alembic.script import ScriptDirectory
from sqlalchemy import MetaData, insert, select

from app.server import events, migrate
from app.server.db import make_engine, make_sessionmaker
from app.server.models import AuditEntry, Patient, SessionEvent, TherapySession, User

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


# Rows of tables that later revisions add, inserted right after upgrading to that
# revision, each written against the revision that adds it.
LATER_SEED: dict[str, dict[str, list[dict]]] = {
    "0002": {
        "session_events": [
            {
                "id": 1,
                "session_id": 9,
                "seq": 2**40,  # beyond 32 bits: the journal's seq is a BIGINT
                "at": T,
                "kind": "fault",
                "state": "faulted",
                "from_state": "running",
                "reason": "the elbow moved at 117°/s, over its 90°/s limit",
                "who": None,
                "session_t": 12.345,
            },
            {
                "id": 2,
                "session_id": 9,
                "seq": None,  # recorded by the web side
                "at": T,
                "kind": "rearm",
                "state": "armed",
                "from_state": "faulted",
                "reason": None,
                "who": "alice",
                "session_t": None,
            },
        ],
    },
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


def _read(url: str, seed: dict[str, list[dict]] = SEED) -> dict[str, list[dict]]:
    """Every seeded table as it is now (reflected: whatever the current revision says)."""
    engine = make_engine(url)
    try:
        meta = MetaData()
        meta.reflect(engine, only=list(seed))
        with engine.connect() as conn:
            return {
                name: [
                    dict(r)
                    for r in conn.execute(
                        select(meta.tables[name]).order_by(meta.tables[name].c.id)
                    ).mappings()
                ]
                for name in seed
            }
    finally:
        engine.dispose()


def _insert(url: str, seed: dict[str, list[dict]]) -> None:
    engine = make_engine(url)
    try:
        meta = MetaData()
        meta.reflect(engine)
        with engine.begin() as conn:
            for name, rows in seed.items():
                conn.execute(insert(meta.tables[name]), rows)
    finally:
        engine.dispose()


def _seeded_columns_intact(now: dict, first: dict, seed: dict[str, list[dict]] = SEED) -> list[str]:
    problems = []
    for name, rows in first.items():
        if len(now[name]) != len(rows):
            problems.append(f"{name}: {len(rows)} rows became {len(now[name])}")
            continue
        for old, new in zip(rows, now[name], strict=True):
            for column in seed[name][0]:
                if column not in new:
                    problems.append(f"{name}.{column}: the column is gone")
                elif new[column] != old[column]:
                    problems.append(f"{name}.{column}: {old[column]!r} became {new[column]!r}")
    return problems


def walk(
    url: str,
    cfg: Config,
    revisions: list[str],
    later: dict[str, dict[str, list[dict]]] = LATER_SEED,
) -> list[str]:
    """Seed at the first revision, go up one step at a time, then down to the first.

    ``later`` rows are inserted right after their revision's upgrade and checked at
    every step while the database is at that revision or above. Returns the problems
    found (empty: the data survived every step).
    """
    _migrate(url, cfg, "upgrade", revisions[0])
    _insert(url, SEED)
    first = _read(url)
    added: dict[str, dict[str, list[dict]]] = {}  # revision → its later rows as read

    def check(step: str, at: int) -> list[str]:
        out = [f"{step}: {p}" for p in _seeded_columns_intact(_read(url), first)]
        for rev, rows in added.items():
            if revisions.index(rev) <= at:
                now = _read(url, later[rev])
                out += [f"{step}: {p}" for p in _seeded_columns_intact(now, rows, later[rev])]
        return out

    problems = []
    for i, rev in enumerate(revisions[1:], start=1):
        _migrate(url, cfg, "upgrade", rev)
        problems += check(f"up to {rev}", i)
        if rev in later:
            _insert(url, later[rev])
            added[rev] = _read(url, later[rev])
    for i in reversed(range(len(revisions) - 1)):
        _migrate(url, cfg, "downgrade", revisions[i])
        problems += check(f"down to {revisions[i]}", i)
    if _read(url) != first:  # back at the first revision: every column exactly as seeded
        problems.append(f"back at {revisions[0]}: the rows differ from the seeded ones")
    return problems


def test_the_revision_list_starts_at_the_first_schema():
    assert REVISIONS[0] == "0001" and REVISIONS[-1] == migrate.head()
    assert set(LATER_SEED) <= set(REVISIONS)  # no seed for a revision that is not shipped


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
            # the walk ended at the first schema, which has no timelines: up again, the
            # table is back, empty, and takes both kinds of events
            assert s.scalars(select(SessionEvent)).all() == []
            events.record(s, 9, "abort", from_state="running", reason="server restarted")
            assert events.ingest(s, [JOURNAL_ENTRY, JOURNAL_ENTRY]) == 1
            s.commit()
            got = s.scalars(select(SessionEvent).order_by(SessionEvent.id)).all()
            assert [(e.kind, e.seq) for e in got] == [("abort", None), ("estop", 2**40)]
            assert got[1].at == T
    finally:
        engine.dispose()


JOURNAL_ENTRY = {
    "v": 1,
    "seq": 2**40,
    "ts": T.timestamp(),
    "session": 9,
    "event": "estop",
    "state": "stopped",
    "from": "running",
    "reason": "emergency stop pressed",
    "who": "alice",
    "user_id": 2,
    "via": None,  # (a listener's STOP would add an audit row: the seeded ids did not
    "session_t": 1.5,  # advance PostgreSQL's sequences, so that is tested elsewhere)
}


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


LOSES_EVENTS = '''"""A revision that loses the rows of a table a later revision (0002) added."""
from alembic import op

revision = "9999"
down_revision = "{head}"
branch_labels = None
depends_on = None


def upgrade():
    op.execute("DELETE FROM session_events WHERE seq IS NULL")
    op.execute("UPDATE session_events SET reason = 'changed'")


def downgrade():
    pass
'''


def test_the_walk_bites_on_rows_of_later_tables(tmp_path, database_factory):
    cfg, revisions = _with_extra_revision(tmp_path, LOSES_EVENTS)
    problems = walk(database_factory("sqlite"), cfg, revisions)
    assert "up to 9999: session_events: 2 rows became 1" in problems
    assert f"down to {migrate.head()}: session_events: 2 rows became 1" in problems
    cfg, revisions = _with_extra_revision(
        tmp_path / "again",
        LOSES_EVENTS.replace("DELETE FROM session_events WHERE seq IS NULL", "SELECT 1"),
    )
    problems = walk(database_factory("sqlite"), cfg, revisions)
    assert (
        "up to 9999: session_events.reason: "
        "'the elbow moved at 117°/s, over its 90°/s limit' became 'changed'" in problems
    )


def test_a_table_copying_revision_keeps_sqlite_data(tmp_path, database_factory):
    cfg, revisions = _with_extra_revision(tmp_path, COPYING)
    assert walk(database_factory("sqlite"), cfg, revisions) == []


def test_usernames_get_their_key_and_existing_tokens_their_version(backend, database_factory):
    """Revision 0003 fills ``username_key`` from the names and starts every user at
    token version 0 (tokens made before carry none, so everyone signs in again)."""
    url = database_factory(backend)
    migrate.upgrade(url, "0002")
    _insert(url, SEED)
    migrate.upgrade(url)
    engine = make_engine(url)
    try:
        with make_sessionmaker(engine)() as s:
            got = [
                (u.username, u.username_key, u.token_version, u.last_seen_at)
                for u in s.scalars(select(User).order_by(User.id))
            ]
    finally:
        engine.dispose()
    assert got == [("admin", "admin", 0, None), ("alice", "alice", 0, None)]


def test_names_differing_only_by_case_refuse_the_upgrade_naming_them(backend, database_factory):
    url = database_factory(backend)
    migrate.upgrade(url, "0002")
    rows = [
        {**SEED["users"][0]},
        {**SEED["users"][0], "id": 2, "username": "ADMIN"},
        {**SEED["users"][0], "id": 3, "username": "Ｂｏｂ"},  # full width
        {**SEED["users"][0], "id": 4, "username": "bob"},
        {**SEED["users"][0], "id": 5, "username": "carol"},
    ]
    _insert(url, {"users": rows})
    with pytest.raises(RuntimeError) as info:
        migrate.upgrade(url)
    message = str(info.value)
    assert "'admin', 'ADMIN'; 'Ｂｏｂ', 'bob'" in message and "carol" not in message
    assert "rename one of each group" in message and "Nothing was changed" in message
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            assert migrate.current(conn) == "0002"
    finally:
        engine.dispose()
