"""``POST /auth/token``: the OAuth2 password flow, answering a bearer token.

Every attempt is audited (``auth.login`` or ``auth.login_failed`` with the reason);
the password never is. The answer to a failure is the same whatever the reason, and
an unknown user costs the same hashing time as a wrong password.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException
from fastapi.security import OAuth2PasswordRequestForm
from sqlalchemy import select

from .. import audit
from ..models import User
from ..schemas import Token, clean_text
from ..security import (
    MAX_PASSWORD_LENGTH,
    SessionDep,
    SettingsDep,
    create_access_token,
    hash_password,
    needs_rehash,
    verify_password,
)

router = APIRouter(prefix="/auth", tags=["auth"])

FAILED = HTTPException(
    401, "incorrect username or password", headers={"WWW-Authenticate": "Bearer"}
)


def _printable(username: str) -> str:
    """The attempted username as it may be stored in the audit (bounded, valid text)."""
    try:
        return clean_text(username)[:64]
    except ValueError:
        return username.encode("utf-8", "replace").decode("utf-8").replace("\x00", "?")[:64]


@router.post("/token", responses={401: {"description": "incorrect username or password"}})
def login(
    form: Annotated[OAuth2PasswordRequestForm, Depends()],
    session: SessionDep,
    settings: SettingsDep,
) -> Token:
    name = _printable(form.username)
    user = None
    if name == form.username and len(form.username) <= 64:
        user = session.scalars(select(User).where(User.username == form.username)).first()
    password_ok = len(form.password) <= MAX_PASSWORD_LENGTH and verify_password(
        user.password_hash if user else None, form.password
    )
    if user is None or not password_ok or not user.active:
        if user is None:
            reason = "unknown user"
        else:
            reason = "wrong password" if not password_ok else "deactivated"
        audit.record(
            session,
            user,
            "auth.login_failed",
            f"user:{user.id}" if user else None,
            {"username": name, "reason": reason},
        )
        session.commit()
        raise FAILED
    if needs_rehash(user.password_hash):
        user.password_hash = hash_password(form.password)
    audit.record(session, user, "auth.login", f"user:{user.id}")
    session.commit()
    return Token(access_token=create_access_token(user, settings))
