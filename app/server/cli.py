"""Command-line entry points of the server: ``exorehab serve`` and ``exorehab admin create``.

``app/cli.py`` wires them with ``app.server.cli.register(sub)``. There is no default
password anywhere: the first admin comes from::

    printf '%s\n' "$PASSWORD" | exorehab admin create --username alice --password-stdin

and ``serve`` says so when no user exists. ``python -m app.server.cli`` runs the same
commands without the rest of the CLI.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from pydantic import ValidationError

from .settings import Settings

__all__ = ["main", "register"]

ROLES = ("admin", "therapist")  # models.ROLES, without importing SQLAlchemy to build a parser


def register(subparsers: Any) -> None:
    """Add ``serve`` and ``admin`` to an ``argparse`` sub-parsers object."""
    s = subparsers.add_parser("serve", help="run the dashboard server (one worker)")
    s.add_argument("--host", default=None, help="address to bind (default 127.0.0.1)")
    s.add_argument("--port", type=int, default=None, help="port (default 8000)")
    s.set_defaults(func=_cmd_serve)

    a = subparsers.add_parser("admin", help="manage users")
    asub = a.add_subparsers(dest="admin_command", required=True, metavar="ACTION")
    c = asub.add_parser("create", help="create a user (the first admin, typically)")
    c.add_argument("--username", required=True)
    c.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from the first line of standard input (required)",
    )
    c.add_argument("--role", choices=ROLES, default="admin")
    c.set_defaults(func=_cmd_admin_create)


def _settings(**overrides: Any) -> Settings | None:
    try:
        return Settings(**{k: v for k, v in overrides.items() if v is not None})
    except ValidationError as e:
        for err in e.errors():
            print(f"exorehab: {err['msg'].removeprefix('Value error, ')}", file=sys.stderr)
        return None


def _count_users(url: str) -> int:
    from sqlalchemy import func, select

    from .db import make_engine
    from .models import User

    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            return conn.scalar(select(func.count()).select_from(User)) or 0
    finally:
        engine.dispose()


def _cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from ..runtime.cpu import allowed_cpus, pin
    from . import migrate
    from .app import create_app
    from .logs import configure_logging

    settings = _settings(host=args.host, port=args.port)
    if settings is None:
        return 2
    migrate.upgrade(settings.database_url)
    if _count_users(settings.database_url) == 0:
        print(
            "exorehab: no user exists yet; create the first admin with\n"
            "  exorehab admin create --username NAME --password-stdin",
            file=sys.stderr,
        )
    docs = " (API docs at /docs)" if settings.docs_enabled else ""
    print(f"exorehab: serving on http://{settings.host}:{settings.port}{docs}")
    sys.stdout.flush()
    configure_logging()
    app = create_app(settings)  # with the control runtime
    rt = getattr(app.state.runtime, "rt_cpu", None)
    if rt is not None and pin(allowed_cpus() - {rt}):
        # the control processes pin themselves to ``rt`` when they start (app.runtime.cpu)
        print(f"exorehab: control loops on CPU {rt}, the server on the others", flush=True)
    try:
        uvicorn.run(
            app,
            host=settings.host,
            port=settings.port,
            workers=1,  # one robot loop: never more than one worker
            log_config=None,
            access_log=False,
            proxy_headers=False,  # the app believes EXOREHAB_TRUSTED_PROXIES only (app.py)
            server_header=False,  # no `server: uvicorn` banner (issue 11)
        )
    finally:
        from . import workers

        workers.shutdown()  # the heavy-check workers end with the server, at once
    return 0


def _read_password(stream: Any) -> str:
    line = stream.readline()
    return line[:-1] if line.endswith("\n") else line


def _cmd_admin_create(args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from . import audit, migrate
    from .db import make_engine, make_sessionmaker
    from .models import User, normalise_username
    from .schemas import UserCreate
    from .security import check_password_policy, hash_password

    if not args.password_stdin:
        print(
            "exorehab: give the password on standard input with --password-stdin "
            "(never on the command line)",
            file=sys.stderr,
        )
        return 2
    password = _read_password(sys.stdin).removesuffix("\r")
    try:
        check_password_policy(password, [args.username])
        UserCreate(username=args.username, password=password, role=args.role)
    except ValidationError as e:
        for err in e.errors():
            print(f"exorehab: {err['loc'][0]}: {err['msg']}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"exorehab: {e}", file=sys.stderr)
        return 2
    settings = _settings()
    if settings is None:
        return 2
    migrate.upgrade(settings.database_url)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            key = normalise_username(args.username)  # names ignore case
            if session.scalars(select(User.id).where(User.username_key == key)).first():
                print(f"exorehab: user {args.username!r} exists already", file=sys.stderr)
                return 1
            user = User(
                username=args.username, password_hash=hash_password(password), role=args.role
            )
            session.add(user)
            session.flush()
            detail = {"role": user.role, "via": "cli"}
            audit.record(session, None, "user.create", f"user:{user.id}", detail)
            session.commit()
            print(f"exorehab: created {args.role} {args.username!r} (id {user.id})")
    finally:
        engine.dispose()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="exorehab", description="exorehab server commands")
    register(parser.add_subparsers(dest="command", required=True, metavar="COMMAND"))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
