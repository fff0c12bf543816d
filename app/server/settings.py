"""Server settings, read from ``EXOREHAB_*`` environment variables (pydantic-settings).

Insecure defaults are refused outside development, after full-stack-fastapi-template:

- ``env=development`` (the default): without ``EXOREHAB_SECRET_KEY``, a random key is
  generated once per data directory and kept in ``<data_dir>/secret_key`` (mode 0600),
  so tokens survive a restart and two data directories never share a key.
- ``env=production``: a missing, short or placeholder secret refuses to start, with a
  message saying how to make one. A wildcard CORS origin is refused too.

Imports nothing from the project.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

__all__ = ["MIN_SECRET_LENGTH", "SECRET_FILE", "InsecureSettings", "Settings"]

MIN_SECRET_LENGTH = 32
"""Characters; HS256 wants a key at least as long as its 256-bit output."""
SECRET_FILE = "secret_key"
"""Name of the generated development key inside the data directory."""
_PLACEHOLDERS = {"changethis", "changeme", "change-me", "secret", "password", "development"}
_HOW_TO = "python -c 'import secrets; print(secrets.token_urlsafe(48))'"


class InsecureSettings(ValueError):
    """The configuration would run the server insecurely; the message says what to fix."""


class Settings(BaseSettings):
    """Everything the server reads from its environment (prefix ``EXOREHAB_``)."""

    model_config = SettingsConfigDict(env_prefix="EXOREHAB_", extra="ignore")

    env: Literal["development", "production"] = "development"
    data_dir: Path = Path("./exorehab-data")
    database_url: str = Field(
        default="",
        description="SQLAlchemy URL; empty means the SQLite file <data_dir>/exorehab.db. "
        "PostgreSQL: postgresql+psycopg://user:password@host:5432/dbname",
    )
    secret_key: SecretStr | None = None
    token_minutes: int = Field(default=60, ge=1, le=24 * 60)
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Allowed browser origins, comma-separated; empty (closed) by default.",
    )

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _split_origins(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [o.strip() for o in value.split(",") if o.strip()]
        return value

    @model_validator(mode="after")
    def _resolve(self) -> Settings:
        self.data_dir = self.data_dir.expanduser().resolve()
        self.data_dir.mkdir(parents=True, exist_ok=True)
        if not self.database_url:
            self.database_url = f"sqlite:///{self.data_dir / 'exorehab.db'}"
        if self.secret_key is not None:
            _check_secret(self.secret_key.get_secret_value())
        elif self.env == "development":
            self.secret_key = SecretStr(_development_secret(self.data_dir / SECRET_FILE))
        else:
            raise InsecureSettings(
                f"EXOREHAB_SECRET_KEY is not set, and env={self.env!r} refuses to start "
                f"without one: set it to a random value of at least {MIN_SECRET_LENGTH} "
                f"characters, e.g. from `{_HOW_TO}`"
            )
        if self.env != "development" and "*" in self.cors_origins:
            raise InsecureSettings(
                "EXOREHAB_CORS_ORIGINS='*' is refused outside development: list the "
                "dashboard's origins explicitly"
            )
        return self

    @property
    def secret(self) -> str:
        """The token signing key (always set once the settings are built)."""
        assert self.secret_key is not None
        return self.secret_key.get_secret_value()


def _check_secret(key: str) -> None:
    if key.strip().lower() in _PLACEHOLDERS or len(set(key)) < 8:
        raise InsecureSettings(
            f"EXOREHAB_SECRET_KEY is a placeholder or has too little variety: use a random "
            f"value, e.g. from `{_HOW_TO}`"
        )
    if len(key) < MIN_SECRET_LENGTH:
        raise InsecureSettings(
            f"EXOREHAB_SECRET_KEY has {len(key)} characters; at least {MIN_SECRET_LENGTH} "
            f"are required, e.g. from `{_HOW_TO}`"
        )


def _development_secret(path: Path) -> str:
    """Read, or create once with mode 0600, the data directory's own random key."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        if stat.S_IMODE(path.stat().st_mode) & 0o077:
            os.chmod(path, 0o600)  # the key signs tokens: owner-only, as when created
        key = path.read_text().strip()
        _check_secret(key)
        return key
    key = secrets.token_urlsafe(48)
    with os.fdopen(fd, "w") as f:
        f.write(key + "\n")
    return key
