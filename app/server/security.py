"""Passwords (argon2id), bearer tokens (JWT, HS256) and the access dependencies.

- ``hash_password`` / ``verify_password``: argon2-cffi's defaults (argon2id, 64 MiB,
  t=3), so a stolen database is slow to crack. A hash made with older parameters is
  reported by ``needs_rehash`` and replaced at the next login.
- Tokens carry ``sub`` (the user id, as text), ``role``, ``iat`` and ``exp``. The role
  in the token is informational: every request reloads the user, so deactivating or
  demoting someone takes effect at once, without waiting for the token to expire.
- ``CurrentUser``: any active user with a valid token; ``AdminUser``: an admin.
  Missing, malformed or expired tokens are 401; a valid non-admin on an admin
  endpoint is 403.
- ``token_user``: the same check for WebSockets, whose token comes as ``?token=``
  (browsers cannot set headers on a WebSocket): the active user, or ``None``.
"""

from __future__ import annotations

import secrets
import unicodedata
from datetime import datetime, timedelta
from functools import cache
from typing import Annotated, Any

import jwt
from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from fastapi import Depends, HTTPException, Request
from fastapi.security import OAuth2PasswordBearer

from .db import SessionDep
from .models import User, utcnow
from .schemas import MAX_ID
from .settings import Settings

__all__ = [
    "ALGORITHM",
    "MAX_PASSWORD_LENGTH",
    "MIN_PASSWORD_LENGTH",
    "TOKEN_URL",
    "AdminUser",
    "CurrentUser",
    "SessionDep",
    "check_password_policy",
    "create_access_token",
    "decode_token",
    "hash_password",
    "needs_rehash",
    "normalise_username",
    "token_user",
    "verify_password",
]

ALGORITHM = "HS256"
TOKEN_URL = "/api/v1/auth/token"
MIN_PASSWORD_LENGTH = 12
MAX_PASSWORD_LENGTH = 256  # bounds the hashing work a login can ask for

_hasher = PasswordHasher()


def normalise_username(name: str) -> str:
    return unicodedata.normalize("NFKC", name).casefold()


@cache
def _dummy_hash() -> str:
    """Verified against when the user does not exist, so that costs the same time."""
    return _hasher.hash(secrets.token_urlsafe(16))


def check_password_policy(password: str) -> None:
    """Raise ``ValueError`` naming the rule a password breaks."""
    if len(password) < MIN_PASSWORD_LENGTH:
        raise ValueError(f"password must have at least {MIN_PASSWORD_LENGTH} characters")
    if len(password) > MAX_PASSWORD_LENGTH:
        raise ValueError(f"password must have at most {MAX_PASSWORD_LENGTH} characters")
    if not password.strip():
        raise ValueError("password must not be blank")


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password_hash: str | None, password: str) -> bool:
    """True when ``password`` matches; a missing user still costs one verification."""
    try:
        return _hasher.verify(password_hash or _dummy_hash(), password) and bool(password_hash)
    except (VerificationError, InvalidHashError, UnicodeError):
        return False


def needs_rehash(password_hash: str) -> bool:
    return _hasher.check_needs_rehash(password_hash)


def create_access_token(
    user: User, settings: Settings, *, now: datetime | None = None, minutes: int | None = None
) -> str:
    issued = now or utcnow()
    claims: dict[str, Any] = {
        "sub": str(user.id),
        "name": user.username,  # who pressed STOP, for the runtime's e-stop listener
        "role": user.role,
        "iat": issued,
        "exp": issued + timedelta(minutes=settings.token_minutes if minutes is None else minutes),
    }
    return jwt.encode(claims, settings.secret, algorithm=ALGORITHM)


VIEW_SCOPE = "view"
"""The ``scope`` claim of a viewing token: it opens one 3D view (its ``target``, e.g.
``sessions/12``) and nothing else. viser's client shows its server URL in its panel and
prints it to the console, so the URL must not carry the user's full bearer token."""


def create_view_token(user: User, settings: Settings, target: str) -> str:
    """A token that opens only the 3D view ``target`` (``sessions/<id>`` or
    ``exercises/<id>``), for as long as a login token lasts."""
    issued = utcnow()
    claims: dict[str, Any] = {
        "sub": str(user.id),
        "name": user.username,  # who pressed STOP, for the runtime's e-stop listener
        "role": user.role,
        "iat": issued,
        "exp": issued + timedelta(minutes=settings.token_minutes),
        "scope": VIEW_SCOPE,
        "target": target,
    }
    return jwt.encode(claims, settings.secret, algorithm=ALGORITHM)


def decode_token(token: str, settings: Settings) -> dict[str, Any]:
    """The claims of a valid, unexpired token; ``jwt.InvalidTokenError`` otherwise."""
    return jwt.decode(
        token, settings.secret, algorithms=[ALGORITHM], options={"require": ["exp", "iat", "sub"]}
    )


oauth2_scheme = OAuth2PasswordBearer(tokenUrl=TOKEN_URL)


def _unauthorized(message: str) -> HTTPException:
    return HTTPException(401, message, headers={"WWW-Authenticate": "Bearer"})


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


def _user_id(claims: dict[str, Any]) -> int | None:
    sub = claims.get("sub")
    if not (isinstance(sub, str) and sub.isascii() and sub.isdigit() and int(sub) <= MAX_ID):
        return None
    return int(sub)


def token_user(
    token: str, settings: Settings, session: Any, view_of: str | None = None
) -> User | None:
    """The active user a bearer ``token`` belongs to; ``None`` if the token is missing,
    malformed, expired, or its user is unknown or deactivated (``session``: a database
    session). A viewing token (:func:`create_view_token`) counts only for the 3D view
    ``view_of`` it was made for."""
    try:
        claims = decode_token(token, settings)
    except jwt.InvalidTokenError:
        return None
    scope = claims.get("scope")
    if scope is not None and (
        scope != VIEW_SCOPE or view_of is None or claims.get("target") != view_of
    ):
        return None
    uid = _user_id(claims)
    user = session.get(User, uid) if uid is not None else None
    return user if user is not None and user.active else None


def get_current_user(
    token: Annotated[str, Depends(oauth2_scheme)], session: SessionDep, settings: SettingsDep
) -> User:
    try:
        claims = decode_token(token, settings)
    except jwt.ExpiredSignatureError:
        raise _unauthorized("token expired: log in again") from None
    except jwt.InvalidTokenError:
        raise _unauthorized("invalid token") from None
    uid = _user_id(claims)
    if uid is None or claims.get("scope") is not None:  # a viewing token opens no API
        raise _unauthorized("invalid token")
    user = session.get(User, uid)
    if user is None or not user.active:
        raise _unauthorized("user unknown or deactivated")
    return user


CurrentUser = Annotated[User, Depends(get_current_user)]


def get_admin_user(user: CurrentUser) -> User:
    if user.role != "admin":
        raise HTTPException(403, "this needs the admin role")
    return user


AdminUser = Annotated[User, Depends(get_admin_user)]
