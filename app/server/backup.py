"""``exorehab backup --out FILE`` and ``exorehab restore FILE``: one archive, any database.

**The archive** is a gzipped tar holding, in this order:

- ``manifest.json``: the format (``FORMAT``), when and by which exorehab version it was
  made, the database backend it came from, the Alembic **schema revision**, and for
  every table and every file its row count or size and its **SHA-256**;
- ``db/<table>.jsonl``: every row of every table of the schema (``models.Base``), one
  canonical JSON object per line (sorted keys; times as ISO 8601 UTC; JSON columns as
  JSON), in primary-key order; the tables come in foreign-key dependency order;
- ``telemetry/...``: every regular file under ``<data_dir>/telemetry/``, byte for byte.

The dump is logical and backend-independent: a backup of SQLite restores into
PostgreSQL and back. The database is read in one transaction (PostgreSQL: REPEATABLE
READ; SQLite: one deferred read transaction, which in WAL mode is a snapshot and never
blocks the server's writers), so the rows agree with each other. Telemetry files of a
session that is running while the backup is made may be cut at their last flush: back
up when no session runs, or accept that.

**Restore** checks before it writes anything: the format, that every archive member is
named in the manifest (no stray or escaping paths), and every checksum. Then it brings
an *empty* database up to the backup's schema revision, which must be this exorehab's
head (otherwise it refuses and says which version to restore with), refuses a database
that holds any row or a data directory that holds telemetry already, inserts every row
in dependency order in one transaction, writes the telemetry files, re-reads the
tables, and checks that their dump gives the manifest's checksums again before it
commits. A failure leaves the database as it was.

**The audit log** is restored too. Its append-only rule refuses UPDATE and DELETE (the
ORM listeners and the database triggers of migration 0001); restore needs neither: it
INSERTs the rows with their original ids and times through SQLAlchemy Core, into a
table it has just checked to be empty. That Core insert (``_insert_rows``) is the one
privileged path that writes audit rows other than ``audit.record``, and only ``restore``
calls it. Nothing is ever changed or removed, so the audit stays append-only.

A backup holds health data (pseudonymous, but health data): the file is written with
mode 0600; keep it encrypted and access-controlled (``docs/deploy.md``).

``register(subparsers)`` adds both commands to an ``argparse`` parser.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import sys
import tarfile
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath
from typing import IO, TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from .settings import Settings

__all__ = [
    "FORMAT",
    "BackupError",
    "Summary",
    "backup",
    "dump_tables",
    "register",
    "restore",
]

FORMAT = "exorehab-backup/1"
MANIFEST = "manifest.json"
TELEMETRY_DIR = "telemetry"
_CHUNK = 1 << 20


class BackupError(RuntimeError):
    """A backup or restore refused or failed; the message says why and what to do."""


@dataclass(frozen=True)
class Summary:
    path: Path
    revision: str
    rows: dict[str, int]
    files: int
    bytes: int


# ---------------------------------------------------------------------------- dump


def _tables() -> list[Any]:
    from .models import Base

    return list(Base.metadata.sorted_tables)  # foreign-key dependency order


def _encode(value: Any) -> Any:
    if isinstance(value, datetime):
        return value.astimezone(UTC).isoformat()
    return value


def _line(row: dict[str, Any]) -> bytes:
    encoded = {k: _encode(v) for k, v in row.items()}
    text = json.dumps(encoded, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return text.encode("utf-8") + b"\n"


def _rows(conn: Any, table: Any) -> Iterator[dict[str, Any]]:
    from sqlalchemy import select

    order = [c for c in table.primary_key.columns] or list(table.columns)
    for row in conn.execute(select(table).order_by(*order)).mappings():
        yield dict(row)


def dump_tables(conn: Any) -> dict[str, bytes]:
    """Every table of the schema as canonical JSON lines (what the archive stores)."""
    return {t.name: b"".join(_line(r) for r in _rows(conn, t)) for t in _tables()}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _telemetry_files(data_dir: Path) -> list[tuple[str, Path]]:
    """``(archive name, path)`` of every regular file under ``data_dir/telemetry``."""
    root = data_dir / TELEMETRY_DIR
    if not root.is_dir():
        return []
    out = []
    for path in sorted(root.rglob("*")):
        if path.is_symlink() or not path.is_file():
            continue  # a symlink could point outside the data directory
        out.append((f"{TELEMETRY_DIR}/{path.relative_to(root).as_posix()}", path))
    return out


def _snapshot_engine(url: str) -> Any:
    """An engine whose transactions read one consistent snapshot of the database."""
    from sqlalchemy import event

    from .db import is_sqlite, make_engine

    if not is_sqlite(url):
        return make_engine(url, isolation_level="REPEATABLE READ")
    engine = make_engine(url)

    def _manual(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None

    def _begin(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN")  # deferred: a WAL read snapshot, no write lock

    event.listen(engine, "connect", _manual)
    event.listen(engine, "begin", _begin)
    return engine


def _check_schema(conn: Any, what: str) -> str:
    """The database's revision, refused unless it is this exorehab's head, with its tables."""
    from sqlalchemy import inspect

    from . import migrate

    revision, head = migrate.current(conn), migrate.head()
    assert head is not None
    if revision != head:
        hint = " (start `exorehab serve` once to migrate it)" if what == "source" else ""
        raise BackupError(
            f"the {what} database is at schema revision {revision!r}, but this exorehab's "
            f"is {head!r}{hint}"
        )
    present = set(inspect(conn).get_table_names()) - {"alembic_version"}
    expected = {t.name for t in _tables()}
    if present != expected:
        raise BackupError(
            f"the {what} database has tables {sorted(present)}, expected {sorted(expected)}"
        )
    return head


def _prepare_target(url: str) -> None:
    """Migrate a blank database to head; refuse one that is anything but blank or at head.

    Checked before migrating, so that restore never upgrades somebody's existing data.
    """
    from sqlalchemy import inspect

    from . import migrate
    from .db import make_engine

    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            revision = migrate.current(conn)
            tables = set(inspect(conn).get_table_names()) - {"alembic_version"}
    finally:
        engine.dispose()
    if revision is None and tables:
        raise BackupError(
            f"the target database holds tables {sorted(tables)} but no schema revision: "
            "restore needs an empty database"
        )
    if revision is not None and revision != migrate.head():
        raise BackupError(
            f"the target database is at schema revision {revision!r}, this exorehab's is "
            f"{migrate.head()!r}: restore into a new, empty database"
        )
    migrate.upgrade(url)


def backup(database_url: str, data_dir: Path, out: Path) -> Summary:
    """Write the archive to ``out`` (atomically: a temporary file renamed at the end)."""
    from importlib.metadata import PackageNotFoundError, version

    from sqlalchemy.engine import make_url

    out = out.expanduser().resolve()
    engine = _snapshot_engine(database_url)
    try:
        with engine.begin() as conn:
            revision = _check_schema(conn, "source")
            dumps = dump_tables(conn)
    finally:
        engine.dispose()
    files = _telemetry_files(data_dir)
    try:
        made_by = version("exorehab")
    except PackageNotFoundError:  # pragma: no cover - a bare checkout
        made_by = "0+unknown"
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "created_at": datetime.now(UTC).isoformat(),
        "exorehab_version": made_by,
        "backend": make_url(database_url).get_backend_name(),
        "schema_revision": revision,
        "tables": [
            {
                "name": name,
                "file": f"db/{name}.jsonl",
                "rows": data.count(b"\n"),
                "sha256": _sha256(data),
            }
            for name, data in dumps.items()
        ],
        "files": [],
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    tmp = Path(tmp_name)
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "wb") as raw, tarfile.open(fileobj=raw, mode="w:gz") as tar:
            # Files first, so that their checksums are of the bytes actually archived;
            # the manifest goes last and restore reads it first (random access).
            for name, data in dumps.items():
                _add_bytes(tar, f"db/{name}.jsonl", data)
            total = 0
            for name, path in files:
                with path.open("rb") as f:
                    size = os.fstat(f.fileno()).st_size
                    digest = _HashingReader(f)
                    info = tarfile.TarInfo(name)
                    info.size, info.mode, info.mtime = size, 0o600, int(path.stat().st_mtime)
                    tar.addfile(info, cast(IO[bytes], digest))
                    if digest.count != size:
                        raise BackupError(f"{name} changed size while it was archived")
                manifest["files"].append({"path": name, "size": size, "sha256": digest.hexdigest()})
                total += size
            _add_bytes(tar, MANIFEST, json.dumps(manifest, indent=2).encode())
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return Summary(
        out, revision, {t["name"]: t["rows"] for t in manifest["tables"]}, len(files), total
    )


class _HashingReader:
    """Reads through a file, hashing what was read (tarfile reads exactly ``size``)."""

    def __init__(self, f: IO[bytes]) -> None:
        self.f, self.h, self.count = f, hashlib.sha256(), 0

    def read(self, size: int = -1) -> bytes:
        data = self.f.read(size)
        self.h.update(data)
        self.count += len(data)
        return data

    def hexdigest(self) -> str:
        return self.h.hexdigest()


def _add_bytes(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size, info.mode, info.mtime = len(data), 0o600, int(datetime.now(UTC).timestamp())
    tar.addfile(info, io.BytesIO(data))


# ------------------------------------------------------------------------- restore


def _read_archive(path: Path) -> tuple[dict[str, Any], tarfile.TarFile]:
    try:
        tar = tarfile.open(path, mode="r:gz")  # noqa: SIM115 - returned open, closed by caller
    except (OSError, tarfile.TarError) as e:
        raise BackupError(f"{path} is not an exorehab backup ({type(e).__name__})") from None
    try:
        member = tar.getmember(MANIFEST)
        f = tar.extractfile(member)
        assert f is not None
        manifest = json.loads(f.read())
    except (KeyError, ValueError, AssertionError, tarfile.TarError):
        tar.close()
        raise BackupError(f"{path} has no readable {MANIFEST}: not an exorehab backup") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        tar.close()
        raise BackupError(f"{path}: unknown backup format {manifest.get('format')!r}")
    return manifest, tar


def _safe_name(name: str) -> bool:
    p = PurePosixPath(name)
    return not p.is_absolute() and ".." not in p.parts and p.parts[:1] in {("db",), ("telemetry",)}


def _verify(manifest: dict[str, Any], tar: tarfile.TarFile) -> dict[str, bytes]:
    """Every member named and checksummed in the manifest; returns the table dumps."""
    tables = {t["file"]: t for t in manifest["tables"]}
    files = {f["path"]: f for f in manifest["files"]}
    expected_tables = [t.name for t in _tables()]
    if [t["name"] for t in manifest["tables"]] != expected_tables:
        raise BackupError(
            f"the backup's tables {[t['name'] for t in manifest['tables']]} are not this "
            f"schema's {expected_tables}"
        )
    seen: set[str] = set()
    dumps: dict[str, bytes] = {}
    for member in tar.getmembers():
        name = member.name
        if name == MANIFEST:
            continue
        if name not in tables and name not in files:
            raise BackupError(f"the backup holds {name!r}, which its manifest does not list")
        if not member.isfile() or not _safe_name(name):
            raise BackupError(f"the backup member {name!r} is not a plain file inside it")
        if name in seen:
            raise BackupError(f"the backup holds {name!r} twice")
        seen.add(name)
        f = tar.extractfile(member)
        assert f is not None
        h = hashlib.sha256()
        data = bytearray() if name in tables else None
        while chunk := f.read(_CHUNK):
            h.update(chunk)
            if data is not None:
                data.extend(chunk)
        entry = tables.get(name) or files[name]
        if h.hexdigest() != entry["sha256"]:
            raise BackupError(
                f"checksum mismatch for {name}: the backup is damaged or was altered; "
                "nothing was restored"
            )
        if data is not None:
            dumps[entry["name"]] = bytes(data)
    missing = (set(tables) | set(files)) - seen
    if missing:
        raise BackupError(f"the backup lacks {sorted(missing)}, which its manifest lists")
    return dumps


def _decode_rows(table: Any, data: bytes) -> list[dict[str, Any]]:
    from .models import UTCDateTime

    times = {c.name for c in table.columns if isinstance(c.type, UTCDateTime)}
    rows = []
    for line in data.splitlines():
        row = json.loads(line)
        for name in times:
            if row.get(name) is not None:
                row[name] = datetime.fromisoformat(row[name])
        rows.append(row)
    return rows


def _insert_rows(conn: Any, table: Any, rows: list[dict[str, Any]]) -> None:
    """THE PRIVILEGED PATH: Core INSERTs with the rows' own ids and times.

    Used by ``restore`` only, into tables it has checked to be empty. For ``audit``
    this bypasses ``audit.record`` (which stamps *now*), never the append-only rule:
    it inserts, and never updates or deletes.
    """
    from sqlalchemy import insert

    if rows:
        conn.execute(insert(table), rows)


def _reset_sequences(conn: Any) -> None:
    """PostgreSQL: the id sequences continue after the restored ids."""
    from sqlalchemy import text

    if conn.dialect.name != "postgresql":
        return  # SQLite takes max(rowid) + 1 by itself
    for table in _tables():
        pk = list(table.primary_key.columns)
        if len(pk) != 1 or not pk[0].autoincrement:
            continue
        col = pk[0].name
        conn.execute(
            text(
                f"SELECT setval(pg_get_serial_sequence(:t, :c), "
                f'COALESCE((SELECT MAX("{col}") FROM "{table.name}"), 1), '
                f'(SELECT MAX("{col}") FROM "{table.name}") IS NOT NULL)'
            ),
            {"t": table.name, "c": col},
        )


def restore(archive: Path, database_url: str, data_dir: Path) -> Summary:
    """Restore ``archive`` into an empty database and data directory (see the module)."""
    from sqlalchemy import func, select

    from . import migrate
    from .db import make_engine

    archive = archive.expanduser().resolve()
    manifest, tar = _read_archive(archive)
    with tar:
        try:
            dumps = _verify(manifest, tar)
        except (KeyError, TypeError, AttributeError) as e:
            raise BackupError(
                f"{archive}: the manifest is malformed ({type(e).__name__}: {e})"
            ) from None
        revision = manifest.get("schema_revision")
        head = migrate.head()
        if revision != head:
            raise BackupError(
                f"the backup is of schema revision {revision!r}, this exorehab's is {head!r}: "
                f"restore it with the exorehab version that made it "
                f"({manifest.get('exorehab_version')}), then upgrade"
            )
        target_files = data_dir / TELEMETRY_DIR
        if target_files.exists() and any(target_files.iterdir()):
            raise BackupError(f"{target_files} is not empty: restore needs an empty data directory")
        _prepare_target(database_url)
        engine = make_engine(database_url)
        written: list[Path] = []
        try:
            with engine.begin() as conn:
                _check_schema(conn, "target")
                for table in _tables():
                    if conn.scalar(select(func.count()).select_from(table)):
                        raise BackupError(
                            f"the target database's table {table.name!r} holds rows: "
                            "restore needs an empty database (a new one, migrated or not)"
                        )
                for table in _tables():
                    _insert_rows(conn, table, _decode_rows(table, dumps[table.name]))
                _reset_sequences(conn)
                for entry in manifest["files"]:
                    member = tar.getmember(entry["path"])
                    src = tar.extractfile(member)
                    assert src is not None
                    dest = data_dir.joinpath(*PurePosixPath(entry["path"]).parts)
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    with dest.open("xb") as out:
                        written.append(dest)
                        while chunk := src.read(_CHUNK):
                            out.write(chunk)
                    if _file_sha256(dest) != entry["sha256"]:
                        raise BackupError(f"{dest} does not match the backup after writing")
                again = dump_tables(conn)
                for t in manifest["tables"]:
                    if _sha256(again[t["name"]]) != t["sha256"]:
                        raise BackupError(
                            f"table {t['name']!r} reads back differently from the backup "
                            "(a type the target database does not keep exactly?): "
                            "nothing was restored"
                        )
        except BaseException:
            for path in written:
                path.unlink(missing_ok=True)
            raise
        finally:
            engine.dispose()
    return Summary(
        archive,
        str(revision),
        {t["name"]: t["rows"] for t in manifest["tables"]},
        len(manifest["files"]),
        sum(f["size"] for f in manifest["files"]),
    )


# ----------------------------------------------------------------------- commands


def register(subparsers: Any) -> None:
    """Add ``backup`` and ``restore`` to an ``argparse`` sub-parsers object."""
    b = subparsers.add_parser(
        "backup", help="write the database and the telemetry files to one archive"
    )
    b.add_argument("--out", required=True, type=Path, help="the archive to write (.tar.gz)")
    b.set_defaults(func=_cmd_backup)
    r = subparsers.add_parser(
        "restore", help="restore an archive of `backup` into an empty database"
    )
    r.add_argument("file", type=Path, help="the archive `exorehab backup` wrote")
    r.set_defaults(func=_cmd_restore)


def _report(verb: str, s: Summary) -> None:
    rows = ", ".join(f"{n} {k}" for k, n in s.rows.items())
    print(
        f"exorehab: {verb} {s.path} (schema {s.revision}): {rows}; "
        f"{s.files} telemetry files, {s.bytes} bytes"
    )


def _run(what: str, done: str, act: Callable[[Settings], Summary]) -> int:
    """Run ``act`` on the configured database and data directory; report in words."""
    from sqlalchemy.exc import SQLAlchemyError

    from .cli import _settings

    settings = _settings()
    if settings is None:
        return 2
    try:
        summary = act(settings)
    except BackupError as e:
        print(f"exorehab: {what} refused: {e}", file=sys.stderr)
        return 1
    except SQLAlchemyError as e:  # the type only: a message may quote row data
        print(f"exorehab: {what} failed: database error ({type(e).__name__})", file=sys.stderr)
        return 1
    _report(done, summary)
    return 0


def _cmd_backup(args: argparse.Namespace) -> int:
    return _run("backup", "wrote", lambda st: backup(st.database_url, st.data_dir, args.out))


def _cmd_restore(args: argparse.Namespace) -> int:
    return _run("restore", "restored", lambda st: restore(args.file, st.database_url, st.data_dir))


def main(argv: list[str] | None = None) -> int:
    """``python -m app.server.backup backup|restore ...`` (``exorehab backup`` is the same)."""
    parser = argparse.ArgumentParser(prog="exorehab", description="backup and restore")
    register(parser.add_subparsers(dest="command", required=True, metavar="COMMAND"))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
