"""Server settings, read from ``EXOREHAB_*`` environment variables (pydantic-settings).

Insecure defaults are refused outside development, after full-stack-fastapi-template:

- ``env=development`` (the default): without ``EXOREHAB_SECRET_KEY``, a random key is
  generated once per data directory and kept in ``<data_dir>/secret_key`` (mode 0600),
  so tokens survive a restart and two data directories never share a key.
- ``env=production``: a missing, short or placeholder secret refuses to start, with a
  message saying how to make one. A wildcard CORS origin is refused too.
- Secrets can come from files instead (Docker/compose secrets):
  ``EXOREHAB_SECRET_KEY_FILE`` holds the token key, ``EXOREHAB_DATABASE_PASSWORD_FILE``
  the database password, put into ``database_url``. A file that cannot be read, or a
  key given both ways, refuses to start.

Imports nothing from the project.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import stat
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import urlsplit
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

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
    secret_key_file: Path | None = Field(
        default=None, description="A file holding the token key (e.g. /run/secrets/token_key)."
    )
    database_password_file: Path | None = Field(
        default=None,
        description="A file holding the database password, put into database_url "
        "(which then carries no password itself).",
    )
    token_minutes: int = Field(default=60, ge=1, le=24 * 60)
    idle_timeout_min: int = Field(
        default=30,
        ge=0,
        le=24 * 60,
        description="Minutes without an authenticated request after which a user's tokens "
        "are refused (sign in again); 0: off. A page following a live session polls, so "
        "it never times out (app.server.security.Activity).",
    )
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Allowed browser origins, comma-separated; empty (closed) by default.",
    )
    # -- sign-in throttling (app.server.ratelimit) ---------------------------------------
    login_max_failures: int = Field(
        default=5,
        ge=1,
        le=100,
        description="Failed sign-ins of one account from one client address before each "
        "next attempt from that pair waits 1, 2, 4, ... s (doubling, up to login_max_delay_s).",
    )
    login_max_delay_s: float = Field(
        default=900.0, ge=1, le=24 * 3600, description="The longest of those waits."
    )
    login_memory_s: float = Field(
        default=24 * 3600.0,
        gt=0,
        le=30 * 24 * 3600,
        description="A pair's failures are forgotten this long after its last one (or at "
        "its next success); a success from an address is remembered this long.",
    )
    login_max_failures_per_ip: int = Field(
        default=20,
        ge=1,
        description="Failed sign-ins per client address over all accounts within "
        "login_window_s (password spraying); an account that signed in from that address "
        "within login_memory_s is not held by it (a ward behind one NAT).",
    )
    login_window_s: float = Field(default=60.0, gt=0, le=24 * 3600)
    login_account_alert: int = Field(
        default=50,
        ge=1,
        description="Failed sign-ins of one account from all addresses within "
        "login_memory_s that are audited as auth.account_attacked (detected, not throttled: "
        "others' failures never hold the right password back).",
    )
    trusted_proxies: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: ["127.0.0.1", "::1"],
        description="Addresses or networks (comma-separated) of the reverse proxies whose "
        "X-Forwarded-For/-Proto are believed (the client address of sign-in throttling and "
        "the logs); anyone else's are ignored. Empty: none. '*' is refused.",
    )
    deadline_max_missed_per_s: int = Field(
        default=50,
        ge=1,
        le=500,
        description="A session faults when its 1 kHz control loop misses more than this many "
        "periods within any one second (the torque is held, then removed).",
    )
    deadline_max_gap_ms: float = Field(
        default=20.0,
        ge=2.0,
        le=100.0,
        description="A session faults when one overrun of its control loop lasts this long "
        "(the arm was uncontrolled for that time).",
    )
    braked_linger_s: float = Field(
        default=120.0,
        ge=1.0,
        le=24 * 3600,
        description="A stopped or faulted session's control process keeps the arm braked "
        "and recorded this long, then ends (re-arming starts a new one).",
    )
    rt_cpu: str = Field(
        default="off",
        description="The CPU of the 1 kHz control loops: off (the scheduler decides), auto "
        "(the last one; the server keeps to the others), or a CPU number (app.runtime.cpu).",
    )
    max_realtime_sessions: str = Field(
        default="auto",
        description="Real-time sessions the control runtime runs at once: auto (one CPU kept "
        "for the rest, half a CPU per session: 2 on 2 CPUs) or a number (app.runtime.cpu). "
        "One more is refused with 503, saying which sessions run.",
    )
    heartbeat_timeout_s: float = Field(
        default=0.5,
        ge=0.1,
        le=10.0,
        description="A control process brakes and exits when the runtime's 100 ms heartbeat "
        "is silent this long (the runtime hung; a dead runtime is seen at once).",
    )
    web_timeout_s: float = Field(
        default=2.0,
        ge=0.5,
        le=60.0,
        description="The control runtime makes a protective stop of every moving session when "
        "the dashboard server is silent this long (or gone); a shorter stall faults nothing.",
    )
    estop_host: str = Field(
        default="127.0.0.1",
        description="Address of the control runtime's own e-stop listener (app.runtime.estop).",
    )
    estop_port: int = Field(
        default=0,
        ge=0,
        le=65535,
        description="Port of the e-stop listener; 0 picks a free one (the dashboard learns "
        "it from each session's estop_url).",
    )
    estop_public_url: str = Field(
        default="",
        max_length=300,
        description="The e-stop listener as browsers reach it: empty for "
        "http://<estop_host>:<estop_port>; '/' when the proxy routes /estop/* to it on the "
        "dashboard's own origin (compose); or a full URL such as https://robot-pc:8443.",
    )
    viewer_port: int = Field(
        default=0,
        ge=0,
        le=65535,
        description="Port of the 3D view's own listener (viser's page and its WebSocket "
        "relays, on an origin of its own so the browser renders it in another process; "
        "app.viewer.listener), on the dashboard's address; 0 picks a free one.",
    )
    viewer_public_url: str = Field(
        default="",
        max_length=300,
        description="The 3D view's listener as browsers reach it: empty for "
        "http://<the dashboard's host name>:<viewer_port>; behind the proxy its own origin, "
        "such as https://exorehab.clinic.lan:8443 (compose). Never the dashboard's origin.",
    )
    content_security_policy: str = Field(
        default="",
        description="Overrides the Content-Security-Policy header (empty: the built-in one).",
    )
    # -- exposure (app.server.metrics, app.server.app) ------------------------------------
    metrics_token: SecretStr | None = Field(
        default=None,
        description="A scraper's token for GET /metrics (sent as 'Authorization: Bearer "
        "<token>', at least MIN_SECRET_LENGTH characters); without it only an admin's "
        "login token opens /metrics.",
    )
    metrics_token_file: Path | None = Field(
        default=None, description="A file holding the metrics token (compose secret)."
    )
    api_docs: bool | None = Field(
        default=None,
        description="Serve /docs, /redoc and /openapi.json; unset: on in development, off "
        "in production (env=production).",
    )
    static_dir: Path | None = Field(
        default=None,
        description="The browser UI's folder (index.html and its assets); unset: the "
        "static/ folder of the source tree, if there is one (app.server.ui).",
    )
    # -- overload guards (app.server.limits) ---------------------------------------------
    max_body_bytes: int = Field(
        default=1 << 20,
        ge=1024,
        le=1 << 30,
        description="A request body larger than this is refused with 413 before it is read "
        "or authenticated (the CSV upload has its own, slightly larger limit).",
    )
    max_inflight_requests: int = Field(
        default=32,
        ge=1,
        le=40,
        description="API requests inside the server at once; more wait (see busy_wait_s). "
        "Kept below the database pool (45 connections) and the thread pool (40): "
        "app.server.limits.InflightLimit says why.",
    )
    busy_wait_s: float = Field(
        default=10.0,
        gt=0,
        le=120,
        description="How long a request waits for a place before a 503 'busy' answer.",
    )
    max_streams_per_user: int = Field(
        default=8, ge=1, le=10_000, description="Live session streams one user may hold open."
    )
    max_streams: int = Field(
        default=64, ge=1, le=10_000, description="Live session streams open on the server."
    )
    max_views_per_user: int = Field(
        default=4, ge=1, le=1000, description="3D views (viser servers) one user may hold."
    )
    max_views: int = Field(
        default=16, ge=1, le=1000, description="3D views (viser servers) on the server."
    )
    worker_processes: int = Field(
        default=1,
        ge=0,
        le=64,
        description="Worker processes for heavy checks (exercise validation, scene paths), "
        "off the web process's event loop and GIL; 0 runs them in the web process.",
    )
    clinic_tz: str = Field(
        default="UTC",
        max_length=64,
        description="The clinic's time zone, an IANA name such as Europe/Paris: the dashboard "
        "shows every date and time in it, and the progress report's from/to dates are days "
        "of its calendar. The API itself always speaks ISO-8601 UTC.",
    )
    clinic_language: Literal["en", "fr"] = Field(
        default="en",
        description="The dashboard's language for accounts that have not chosen one "
        "(each user can choose English or French; the API's own messages follow the "
        "request's Accept-Language).",
    )
    hardware_networks: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: list(_default_hardware_networks()),
        description="Networks a hardware session's host may be in, comma-separated "
        "(default: loopback, 10.0.0.0/8, 172.16.0.0/12, 192.168.0.0/16, fc00::/7). "
        "Link-local (cloud metadata), multicast, broadcast and unspecified addresses are "
        "refused whatever this says (app.runtime.targets).",
    )

    @field_validator("hardware_networks", mode="before")
    @classmethod
    def _check_hardware_networks(cls, value: Any) -> Any:
        from ..runtime.targets import parse_networks

        if isinstance(value, str):
            value = [n.strip() for n in value.split(",") if n.strip()]
        try:
            parse_networks(value)
        except ValueError as e:
            raise ValueError(f"EXOREHAB_HARDWARE_NETWORKS: {e}") from None
        return value

    @field_validator("clinic_tz")
    @classmethod
    def _check_clinic_tz(cls, value: str) -> str:
        value = value.strip()
        try:
            if not value or value.startswith(("/", ".")) or ".." in value:
                raise ValueError(value)
            ZoneInfo(value)
        except (ValueError, ZoneInfoNotFoundError):
            raise ValueError(
                f"EXOREHAB_CLINIC_TZ={value!r} is not a time zone: give an IANA name such as "
                "Europe/Paris, America/Montreal or UTC"
            ) from None
        return value

    @property
    def clinic_zone(self) -> ZoneInfo:
        """The clinic's time zone (``clinic_tz``), for dates of its calendar."""
        return ZoneInfo(self.clinic_tz)

    @field_validator("cors_origins", "trusted_proxies", mode="before")
    @classmethod
    def _split_origins(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [o.strip() for o in value.split(",") if o.strip()]
        return value

    @field_validator("trusted_proxies")
    @classmethod
    def _check_trusted_proxies(cls, value: list[str]) -> list[str]:
        for entry in value:
            try:
                ipaddress.ip_network(entry, strict=False)
            except ValueError:
                raise ValueError(
                    f"trusted proxy {entry!r}: give the proxy's IP address or network "
                    "(e.g. 172.30.42.10 or 10.0.0.0/24), never '*'"
                ) from None
        return value

    @field_validator("viewer_public_url")
    @classmethod
    def _check_viewer_public_url(cls, value: str) -> str:
        value = value.strip()
        if not value:
            return ""
        parts = urlsplit(value)
        if parts.scheme not in ("http", "https") or not parts.hostname or parts.query:
            raise ValueError(
                "EXOREHAB_VIEWER_PUBLIC_URL must be an absolute http(s) URL of an origin of "
                f"its own (e.g. https://exorehab.clinic.lan:8443), not {value!r}"
            )
        return value.rstrip("/")

    @field_validator("static_dir")
    @classmethod
    def _check_static_dir(cls, value: Path | None) -> Path | None:
        if value is None:
            return None
        value = value.expanduser().resolve()
        if not (value / "index.html").is_file():
            raise ValueError(f"EXOREHAB_STATIC_DIR={str(value)!r} holds no index.html")
        return value

    @field_validator("rt_cpu")
    @classmethod
    def _check_rt_cpu(cls, value: str) -> str:
        from ..runtime.cpu import resolve_rt_cpu

        resolve_rt_cpu(value)  # a clear error now, not at the first session
        return value

    @field_validator("max_realtime_sessions")
    @classmethod
    def _check_max_realtime(cls, value: str) -> str:
        from ..runtime.cpu import realtime_capacity

        realtime_capacity(value)
        return value

    @model_validator(mode="after")
    def _resolve(self) -> Settings:
        self.data_dir = self.data_dir.expanduser().resolve()
        self.data_dir.mkdir(parents=True, exist_ok=True)
        if not self.database_url:
            self.database_url = f"sqlite:///{self.data_dir / 'exorehab.db'}"
        if self.database_password_file is not None:
            from sqlalchemy.engine import make_url  # here: building the CLI parser stays light

            password = _read_secret_file(self.database_password_file, "DATABASE_PASSWORD")
            url = make_url(self.database_url)
            if url.password is not None:
                raise InsecureSettings(
                    "EXOREHAB_DATABASE_URL carries a password and EXOREHAB_DATABASE_PASSWORD_FILE "
                    "is set too: give the password one way only"
                )
            self.database_url = url.set(password=password).render_as_string(hide_password=False)
        if self.secret_key_file is not None:
            if self.secret_key is not None:
                raise InsecureSettings(
                    "both EXOREHAB_SECRET_KEY and EXOREHAB_SECRET_KEY_FILE are set: give the "
                    "token key one way only"
                )
            self.secret_key = SecretStr(_read_secret_file(self.secret_key_file, "SECRET_KEY"))
        if self.secret_key is not None:
            _check_secret(self.secret_key.get_secret_value())
        elif self.env == "development":
            self.secret_key = SecretStr(_development_secret(self.data_dir / SECRET_FILE))
        else:
            raise InsecureSettings(
                f"EXOREHAB_SECRET_KEY is not set, and env={self.env!r} refuses to start "
                f"without one: set it (or EXOREHAB_SECRET_KEY_FILE, a file holding it) to a "
                f"random value of at least {MIN_SECRET_LENGTH} characters, e.g. from "
                f"`{_HOW_TO}`"
            )
        if self.metrics_token_file is not None:
            if self.metrics_token is not None:
                raise InsecureSettings(
                    "both EXOREHAB_METRICS_TOKEN and EXOREHAB_METRICS_TOKEN_FILE are set: give "
                    "the metrics token one way only"
                )
            token = _read_secret_file(self.metrics_token_file, "METRICS_TOKEN")
            self.metrics_token = SecretStr(token)
        if self.metrics_token is not None:
            _check_secret(self.metrics_token.get_secret_value(), "EXOREHAB_METRICS_TOKEN")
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

    @property
    def production(self) -> bool:
        """Production mode: ``EXOREHAB_ENV=production`` (the image's default)."""
        return self.env == "production"

    @property
    def docs_enabled(self) -> bool:
        """Whether ``/docs``, ``/redoc`` and ``/openapi.json`` are served: ``api_docs``
        when set, else outside production only."""
        return self.api_docs if self.api_docs is not None else not self.production


def _check_secret(key: str, name: str = "EXOREHAB_SECRET_KEY") -> None:
    if key.strip().lower() in _PLACEHOLDERS or len(set(key)) < 8:
        raise InsecureSettings(
            f"{name} is a placeholder or has too little variety: use a random "
            f"value, e.g. from `{_HOW_TO}`"
        )
    if len(key) < MIN_SECRET_LENGTH:
        raise InsecureSettings(
            f"{name} has {len(key)} characters; at least {MIN_SECRET_LENGTH} "
            f"are required, e.g. from `{_HOW_TO}`"
        )


def _read_secret_file(path: Path, name: str) -> str:
    """The first line of a secret file, stripped; refused when missing or empty."""
    try:
        lines = path.expanduser().read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeError) as e:
        raise InsecureSettings(
            f"EXOREHAB_{name}_FILE={str(path)!r} cannot be read ({type(e).__name__})"
        ) from None
    value = lines[0].strip() if lines else ""
    if not value:
        raise InsecureSettings(f"EXOREHAB_{name}_FILE={str(path)!r} is empty")
    return value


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


def _default_hardware_networks() -> tuple[str, ...]:
    from ..runtime.targets import DEFAULT_NETWORKS

    return DEFAULT_NETWORKS
