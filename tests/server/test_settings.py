"""Settings: development generates its own key; elsewhere insecure secrets refuse to start."""

from __future__ import annotations

import os
import stat

import pytest
from pydantic import ValidationError

from app.server.settings import MIN_SECRET_LENGTH, SECRET_FILE, Settings

GOOD = "Jq3v-9xK2pLm7RtZ8wYb4NcF6hDs1GaE0uVo5iQe"  # 40 random-looking characters


def test_development_generates_a_private_key_once_per_data_dir(tmp_path):
    first = Settings(data_dir=tmp_path / "a")
    path = tmp_path / "a" / SECRET_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(first.secret) >= MIN_SECRET_LENGTH
    assert Settings(data_dir=tmp_path / "a").secret == first.secret  # kept across restarts
    assert Settings(data_dir=tmp_path / "b").secret != first.secret  # never shared


def test_development_key_file_with_loose_permissions_is_tightened(tmp_path):
    Settings(data_dir=tmp_path)
    os.chmod(tmp_path / SECRET_FILE, 0o644)
    Settings(data_dir=tmp_path)
    assert stat.S_IMODE((tmp_path / SECRET_FILE).stat().st_mode) == 0o600


def test_defaults_put_a_sqlite_file_in_the_created_data_dir(tmp_path):
    s = Settings(data_dir=tmp_path / "new" / "dir")
    assert (tmp_path / "new" / "dir").is_dir()
    assert s.database_url == f"sqlite:///{(tmp_path / 'new' / 'dir').resolve()}/exorehab.db"
    assert (s.env, s.host, s.port, s.cors_origins) == ("development", "127.0.0.1", 8000, [])


def test_production_without_a_secret_refuses_to_start(tmp_path, monkeypatch):
    monkeypatch.setenv("EXOREHAB_ENV", "production")
    with pytest.raises(ValidationError, match="EXOREHAB_SECRET_KEY is not set"):
        Settings(data_dir=tmp_path)
    assert not (tmp_path / SECRET_FILE).exists()  # and no key was made up


@pytest.mark.parametrize(
    ("key", "why"),
    [
        ("short-but-random-Zx81", "at least 32"),
        ("changethis", "placeholder"),
        ("a" * 48, "placeholder or has too little variety"),
    ],
)
def test_production_refuses_weak_secrets(tmp_path, monkeypatch, key, why):
    monkeypatch.setenv("EXOREHAB_ENV", "production")
    monkeypatch.setenv("EXOREHAB_SECRET_KEY", key)
    with pytest.raises(ValidationError, match=why):
        Settings(data_dir=tmp_path)


def test_production_with_a_proper_secret_starts(tmp_path, monkeypatch):
    monkeypatch.setenv("EXOREHAB_ENV", "production")
    monkeypatch.setenv("EXOREHAB_SECRET_KEY", GOOD)
    monkeypatch.setenv("EXOREHAB_CORS_ORIGINS", "https://a.example, https://b.example")
    monkeypatch.setenv("EXOREHAB_TOKEN_MINUTES", "15")
    s = Settings(data_dir=tmp_path)
    assert s.secret == GOOD
    assert s.cors_origins == ["https://a.example", "https://b.example"]
    assert s.token_minutes == 15
    assert GOOD not in repr(s)  # the key never shows in a repr (or a log of one)


def test_production_refuses_a_wildcard_cors_origin(tmp_path):
    with pytest.raises(ValidationError, match="CORS"):
        Settings(data_dir=tmp_path, env="production", secret_key=GOOD, cors_origins="*")


def test_an_explicit_short_key_is_refused_in_development_too(tmp_path):
    with pytest.raises(ValidationError, match="at least 32"):
        Settings(data_dir=tmp_path, secret_key="0123456789abcdef")


def test_the_clinics_language_is_english_or_french(tmp_path, monkeypatch):
    assert Settings(data_dir=tmp_path).clinic_language == "en"
    monkeypatch.setenv("EXOREHAB_CLINIC_LANGUAGE", "fr")
    assert Settings(data_dir=tmp_path).clinic_language == "fr"
    monkeypatch.setenv("EXOREHAB_CLINIC_LANGUAGE", "de")
    with pytest.raises(ValidationError, match="clinic_language"):
        Settings(data_dir=tmp_path)
