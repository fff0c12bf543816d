"""``exorehab admin create`` (password on stdin only) and ``exorehab serve``."""

from __future__ import annotations

import io
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.server import Settings, create_app, migrate
from app.server.cli import main
from app.server.db import make_engine, make_sessionmaker
from app.server.models import AuditEntry, User

from .conftest import login

ROOT = Path(__file__).resolve().parents[2]
GOOD_PASSWORD = "a very long admin password"


@pytest.fixture
def cli_env(monkeypatch, tmp_path, database_url) -> Settings:
    monkeypatch.setenv("EXOREHAB_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("EXOREHAB_DATABASE_URL", database_url)
    return Settings()


def _admin_create(monkeypatch, stdin: str, *args: str) -> int:
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    return main(["admin", "create", *args])


def _users(settings: Settings) -> list[tuple[str, str]]:
    migrate.upgrade(settings.database_url)  # a refused command may not have migrated
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            return [(u.username, u.role) for u in s.scalars(select(User).order_by(User.id))]
    finally:
        engine.dispose()


def test_admin_create_reads_the_password_from_stdin(cli_env, monkeypatch, capsys):
    rc = _admin_create(monkeypatch, GOOD_PASSWORD + "\n", "--username", "root", "--password-stdin")
    assert rc == 0 and "created admin 'root'" in capsys.readouterr().out
    assert _users(cli_env) == [("root", "admin")]
    with TestClient(create_app(cli_env)) as client:  # the new admin can log in
        headers = login(client, "root", GOOD_PASSWORD)
        assert client.get("/api/v1/audit", headers=headers).status_code == 200
    engine = make_engine(cli_env.database_url)
    with make_sessionmaker(engine)() as s:
        first = s.scalars(select(AuditEntry).order_by(AuditEntry.id)).first()
        assert first is not None and (first.action, first.detail) == (
            "user.create",
            {"role": "admin", "via": "cli"},
        )
    engine.dispose()


def test_admin_create_with_a_therapist_role_and_a_duplicate(cli_env, monkeypatch, capsys):
    args = ("--username", "tina", "--password-stdin", "--role", "therapist")
    assert _admin_create(monkeypatch, GOOD_PASSWORD, *args) == 0
    assert _admin_create(monkeypatch, GOOD_PASSWORD, *args) == 1
    assert "exists already" in capsys.readouterr().err
    variant = ("--username", "TINA", "--password-stdin", "--role", "therapist")
    assert _admin_create(monkeypatch, GOOD_PASSWORD, *variant) == 1  # names ignore case
    assert "exists already" in capsys.readouterr().err
    assert _users(cli_env) == [("tina", "therapist")]


@pytest.mark.parametrize(
    ("stdin", "message"),
    [
        ("\n", "at least 12"),
        ("", "at least 12"),
        ("short\n", "at least 12"),
        (" " * 20, "blank"),
        ("aaaaaaaaaaaa\n", "too easy to guess"),  # the policy of the API (security)
    ],
)
def test_admin_create_refuses_empty_or_short_passwords(
    cli_env, monkeypatch, capsys, stdin, message
):
    rc = _admin_create(monkeypatch, stdin, "--username", "root", "--password-stdin")
    assert rc == 2 and message in capsys.readouterr().err
    assert _users(cli_env) == []


def test_admin_create_needs_password_stdin(cli_env, monkeypatch, capsys):
    rc = _admin_create(monkeypatch, GOOD_PASSWORD, "--username", "root")
    assert rc == 2 and "--password-stdin" in capsys.readouterr().err


def test_admin_create_refuses_a_bad_username(cli_env, monkeypatch, capsys):
    rc = _admin_create(monkeypatch, GOOD_PASSWORD, "--username", "x y", "--password-stdin")
    assert rc == 2 and "username" in capsys.readouterr().err


def test_admin_create_refuses_insecure_production_settings(cli_env, monkeypatch, capsys):
    monkeypatch.setenv("EXOREHAB_ENV", "production")
    rc = _admin_create(monkeypatch, GOOD_PASSWORD, "--username", "root", "--password-stdin")
    assert rc == 2 and "EXOREHAB_SECRET_KEY is not set" in capsys.readouterr().err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_serve_prints_its_url_hints_at_admin_create_and_answers(tmp_path):
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("EXOREHAB_")}
    env["EXOREHAB_DATA_DIR"] = str(tmp_path / "data")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.server.cli",
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = f"http://127.0.0.1:{port}"
        for _ in range(150):  # at most ~15 s to start
            if proc.poll() is not None:
                break
            try:
                r = httpx.get(f"{url}/healthz", timeout=1.0)
                break
            except httpx.TransportError:
                time.sleep(0.1)
        else:
            pytest.fail("the server did not answer within 15 s")
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert r.status_code == 200 and r.json() == {"status": "ok"}
        assert httpx.get(f"{url}/readyz", timeout=2.0).json()["ready"] is True
    finally:
        proc.terminate()
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate(timeout=10)
    assert f"serving on {url}" in out
    assert "exorehab admin create --username NAME --password-stdin" in err
    assert (tmp_path / "data" / "exorehab.db").exists()
    lines = [ln for ln in err.splitlines() if ln.startswith("{")]
    assert any('"GET /healthz 200"' in ln for ln in lines)  # JSON access lines


def test_the_cli_offers_the_roles_the_database_accepts():
    from app.server import cli, models

    assert cli.ROLES == models.ROLES
