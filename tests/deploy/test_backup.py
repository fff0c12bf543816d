"""Backup and restore: back up, wipe, restore, and find the same rows and files.

Every table is filled (users, patients, exercises, sessions, audit), with telemetry
files (binary, nested, empty). The comparison reads both databases through the ORM's
tables, independently of the archive's own dump, and compares files byte for byte.
"""

from __future__ import annotations

import io
import json
import os
import stat
import tarfile
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from sqlalchemy import insert, select, update
from sqlalchemy.exc import DBAPIError

from app.server import audit, migrate
from app.server.backup import BackupError, backup, main, restore
from app.server.db import make_engine, make_sessionmaker
from app.server.models import (
    Assessment,
    AuditEntry,
    Base,
    Exercise,
    Patient,
    SessionEvent,
    TherapySession,
    User,
)

from .conftest import PG_URL

T0 = datetime(2026, 3, 1, 9, 30, 15, 123456, tzinfo=UTC)


def _fill(url: str, data_dir: Path) -> None:
    migrate.upgrade(url)
    engine = make_engine(url)
    try:
        with make_sessionmaker(engine)() as s:
            admin = User(username="admin", password_hash="$argon2id$x", role="admin")
            alice = User(
                username="alice", password_hash="$argon2id$y", role="therapist", active=False
            )
            s.add_all([admin, alice])
            s.flush()
            p = Patient(
                code="P-001",
                height_m=1.72,
                mass_kg=70.25,
                arm_side="left",
                upper_arm_m=0.3012345678901234,
                forearm_m=None,
                rom_lower_deg=[-30.0, -20.5, -60.0, 5.0, -70.0, -20.0, -40.0],
                rom_upper_deg=[100.0, 120.0, 60.0, 110.0, 70.0, 15.0, 50.0],
                mas_level=2,
                notes='ünïcode, "quotes"\nand a second line',
                therapist_id=alice.id,
                created_at=T0,
                updated_at=T0 + timedelta(microseconds=1),
            )
            ex = Exercise(
                slug="custom-reach",
                name="Reach",
                kind="joint",
                definition={"t": [0.0, 1.5], "q_deg": [[0.0] * 7, [10.0] * 7], "nested": {"a": 1}},
                owner_id=alice.id,
            )
            s.add_all([p, ex])
            s.flush()
            for i, state in enumerate(("completed", "aborted")):
                s.add(
                    TherapySession(
                        patient_id=p.id,
                        therapist_id=alice.id,
                        mode="assistive",
                        exercises=[{"exercise_id": ex.id, "repetitions": 3, "speed": 0.5}],
                        controller="rbf-ftsmc-pp",
                        gains={"k1": [1.0, 2.0], "adaptation": "lyapunov"},
                        plant={"kind": "hardware", "host": "10.0.0.5", "port": 5005},
                        clock="fast",
                        state=state,
                        fault=None if i == 0 else "server restarted mid-session",
                        progress=0.75,
                        loop_health={"lateness_p99_us": 212.5, "missed_deadlines": 0},
                        started_at=T0,
                        ended_at=T0 + timedelta(minutes=12),
                        metrics={"iae": [0.1, 0.2]} if i == 0 else None,
                        telemetry_path=f"telemetry/session-{i + 1}/telemetry.bin",
                    )
                )
            s.flush()
            s.add(
                Assessment(
                    patient_id=p.id,
                    therapist_id=alice.id,
                    session_id=1,
                    kind="rom-active",
                    joints=[4, 7],
                    results={"lower_deg": [None, None, None, 9.5, None, None, -40.25],
                             "upper_deg": [None, None, None, 101.0, None, None, 50.0]},
                    proposed_lower_deg=[-30.0, -20.5, -60.0, 10.0, -70.0, -20.0, -40.0],
                    proposed_upper_deg=[100.0, 120.0, 60.0, 101.0, 70.0, 15.0, 50.0],
                    accepted_by=admin.id,
                    accepted_at=T0 + timedelta(minutes=13),
                    created_at=T0,
                )
            )  # fmt: skip
            for seq, kind, st in ((7, "start", "running"), (8, "fault", "faulted")):
                s.add(
                    SessionEvent(
                        session_id=1,
                        seq=seq,
                        at=T0 + timedelta(seconds=seq),
                        kind=kind,
                        state=st,
                        from_state="armed" if kind == "start" else "running",
                        reason="J4 tracking error stayed outside its band" if seq == 8 else None,
                        who="alice" if seq == 7 else None,
                        session_t=1.25 * seq,
                    )
                )
            audit.record(s, None, "user.create", f"user:{admin.id}", {"via": "cli"})
            audit.record(s, admin, "patient.update", "patient:1", {"rom": [1, 2]})
            audit.record(s, alice, "auth.login_failed", None, None)
            s.commit()
    finally:
        engine.dispose()
    root = data_dir / "telemetry"
    (root / "session-1").mkdir(parents=True)
    (root / "session-2" / "deep").mkdir(parents=True)
    (root / "session-1" / "telemetry.bin").write_bytes(os.urandom(300_000))
    (root / "session-2" / "telemetry.bin").write_bytes(bytes(range(256)) * 10)
    (root / "session-2" / "deep" / "empty.csv").write_bytes(b"")


def _rows(url: str) -> dict[str, list[dict]]:
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            return {
                t.name: [
                    dict(r) for r in conn.execute(select(t).order_by(*t.primary_key)).mappings()
                ]
                for t in Base.metadata.sorted_tables
            }
    finally:
        engine.dispose()


def _files(data_dir: Path) -> dict[str, bytes]:
    root = data_dir / "telemetry"
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


@pytest.mark.parametrize("target", ["sqlite", "postgresql"])
def test_backup_wipe_restore_gives_identical_rows_and_files(
    backend, target, database_factory, tmp_path
):
    if target == "postgresql" and not PG_URL:
        pytest.skip("EXOREHAB_TEST_PG_URL is not set: cross-backend restore not run")
    source, src_dir = database_factory(backend), tmp_path / "src"
    _fill(source, src_dir)
    out = tmp_path / "backups" / "b.tar.gz"
    summary = backup(source, src_dir, out)
    assert summary.rows == {
        "users": 2,
        "patients": 1,
        "exercises": 1,
        "sessions": 2,
        "session_events": 2,
        "audit": 3,
        "assessments": 1,
    }
    assert summary.files == 3
    assert stat.S_IMODE(out.stat().st_mode) == 0o600  # it holds health data

    fresh, fresh_dir = database_factory(target), tmp_path / "fresh"  # the wipe
    restored = restore(out, fresh, fresh_dir)
    assert restored.rows == summary.rows
    before, after = _rows(source), _rows(fresh)
    assert before == after
    assert all(before[name] for name in before)  # every table held rows: nothing vacuous
    assert after["sessions"][0]["started_at"] == T0  # aware UTC, to the microsecond
    assert _files(fresh_dir) == _files(src_dir)

    # The restored database works on: new rows get new ids, the audit is append-only.
    engine = make_engine(fresh)
    try:
        with make_sessionmaker(engine)() as s:
            u = User(username="carol", password_hash="h", role="therapist")
            s.add(u)
            s.commit()
            assert u.id == 3
        with pytest.raises(DBAPIError, match="append-only"), engine.begin() as conn:
            conn.execute(update(AuditEntry.__table__).values(action="x"))
    finally:
        engine.dispose()


def test_restore_refuses_a_database_that_holds_rows(database_factory, backend, tmp_path):
    source = database_factory(backend)
    _fill(source, tmp_path / "src")
    backup(source, tmp_path / "src", tmp_path / "b.tar.gz")
    target = database_factory(backend)
    migrate.upgrade(target)
    engine = make_engine(target)
    with engine.begin() as conn:
        conn.execute(
            insert(User.__table__).values(
                username="someone", password_hash="h", role="admin", created_at=T0
            )
        )
    engine.dispose()
    with pytest.raises(BackupError, match="holds rows"):
        restore(tmp_path / "b.tar.gz", target, tmp_path / "fresh")
    assert len(_rows(target)["users"]) == 1  # untouched
    with pytest.raises(BackupError, match="empty data directory"):
        restore(tmp_path / "b.tar.gz", database_factory(backend), tmp_path / "src")


def _rewrite(archive: Path, out: Path, change) -> None:
    """Copy ``archive`` to ``out``, passing each member's (name, bytes) through ``change``."""
    with tarfile.open(archive, "r:gz") as src, tarfile.open(out, "w:gz") as dst:
        for m in src.getmembers():
            f = src.extractfile(m)
            assert f is not None
            for name, data in change(m.name, f.read()):
                info = tarfile.TarInfo(name)
                info.size = len(data)
                dst.addfile(info, io.BytesIO(data))


def _manifest_edit(edit):
    def change(name, data):
        if name == "manifest.json":
            manifest = json.loads(data)
            edit(manifest)
            data = json.dumps(manifest).encode()
        return [(name, data)]

    return change


def _tamper_row(name, data):
    if name == "db/patients.jsonl":
        data = data.replace(b'"mas_level":2', b'"mas_level":4')
    return [(name, data)]


def _tamper_file(name, data):
    if name == "telemetry/session-2/telemetry.bin":
        data = b"\xff" + data[1:]
    return [(name, data)]


def _stray(name, data):
    out = [(name, data)]
    if name == "manifest.json":
        out.append(("telemetry/../../escape.txt", b"x"))
    return out


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (_tamper_row, "checksum mismatch for db/patients.jsonl"),
        (_tamper_file, "checksum mismatch for telemetry/session-2/telemetry.bin"),
        (_stray, "does not list"),
        (_manifest_edit(lambda m: m.update(schema_revision="0000")), "schema revision '0000'"),
        (_manifest_edit(lambda m: m.update(format="other/9")), "unknown backup format"),
        (_manifest_edit(lambda m: m["files"].pop()), "does not list"),
        (_manifest_edit(lambda m: m["tables"][0].pop("sha256")), "manifest is malformed"),
    ],
    ids=["row", "file", "stray-path", "revision", "format", "unlisted", "malformed"],
)
def test_restore_refuses_a_damaged_or_mismatched_backup(
    change, message, database_factory, tmp_path
):
    source = database_factory("sqlite")
    _fill(source, tmp_path / "src")
    good = tmp_path / "good.tar.gz"
    backup(source, tmp_path / "src", good)
    bad = tmp_path / "bad.tar.gz"
    _rewrite(good, bad, change)
    target = database_factory("sqlite")
    with pytest.raises(BackupError, match=message):
        restore(bad, target, tmp_path / "fresh")
    assert not (tmp_path / "fresh" / "telemetry").exists()  # nothing written
    # and the untouched copy restores: the refusal was the change's doing
    restore(good, target, tmp_path / "fresh")


def test_backup_refuses_an_unmigrated_database(database_factory, tmp_path):
    url = database_factory("sqlite")
    migrate.upgrade(url)
    migrate.downgrade(url, "base")
    with pytest.raises(BackupError, match="schema revision None"):
        backup(url, tmp_path, tmp_path / "b.tar.gz")
    assert not (tmp_path / "b.tar.gz").exists()


def test_the_commands_back_up_and_restore_from_the_environment(
    monkeypatch, capsys, database_factory, tmp_path
):
    source = database_factory("sqlite")
    _fill(source, tmp_path / "src")
    monkeypatch.setenv("EXOREHAB_DATA_DIR", str(tmp_path / "src"))
    monkeypatch.setenv("EXOREHAB_DATABASE_URL", source)
    assert main(["backup", "--out", str(tmp_path / "b.tar.gz")]) == 0
    assert "2 users" in capsys.readouterr().out
    target = database_factory("sqlite")
    monkeypatch.setenv("EXOREHAB_DATA_DIR", str(tmp_path / "fresh"))
    monkeypatch.setenv("EXOREHAB_DATABASE_URL", target)
    assert main(["restore", str(tmp_path / "b.tar.gz")]) == 0
    assert main(["restore", str(tmp_path / "b.tar.gz")]) == 1  # a second time: not empty
    assert "restore refused" in capsys.readouterr().err
    assert _rows(target) == _rows(source)
