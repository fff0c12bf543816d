"""``POST /auth/token``: the OAuth2 password flow, answering a bearer token.

Every attempt is audited (``auth.login`` or ``auth.login_failed`` with the reason);
the password never is. The answer to a failure is the same whatever the reason, and
an unknown user costs the same hashing time as a wrong password.

Failures are throttled (``app.state.login_limiter``, see ``ratelimit``), keyed by the
normalised account name (``normalise_username``) and the client address (the trusted
proxy's ``X-Forwarded-For`` only): progressive delays per (account, address), a cap per
address over all accounts; a throttled attempt is answered 429 with ``Retry-After``
before any password is checked. Others' failures never hold back the right password
from an address that has not failed. Audited: every failure (``auth.login_failed``,
with the address), each delay or block a failure starts (``auth.throttled``: scope,
failures, wait) and an account failing from everywhere (``auth.account_attacked``).
The refused attempts themselves are logged only, so a flood cannot fill the audit.
"""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from fastapi.security import OAuth2PasswordRequestForm
from sqlalchemy import select

from .. import audit
from ..models import User
from ..ratelimit import LoginLimiter, Throttled
from ..schemas import Token, clean_text
from ..security import (
    MAX_PASSWORD_LENGTH,
    CurrentUser,
    SessionDep,
    SettingsDep,
    activity,
    create_access_token,
    hash_password,
    needs_rehash,
    normalise_username,
    revoke_tokens,
    verify_password,
)

router = APIRouter(prefix="/auth", tags=["auth"])

FAILED = HTTPException(
    401, "incorrect username or password", headers={"WWW-Authenticate": "Bearer"}
)
log = logging.getLogger("exorehab.auth")


def _printable(username: str) -> str:
    """The attempted username as it may be stored in the audit (bounded, valid text)."""
    try:
        return clean_text(username)[:64]
    except ValueError:
        return username.encode("utf-8", "replace").decode("utf-8").replace("\x00", "?")[:64]


def _too_many(throttled: Throttled) -> HTTPException:
    where = (
        "for this account from this address"
        if throttled.scope == "account"
        else "from this address"
    )
    return HTTPException(
        429,
        f"too many failed sign-ins {where}: try again in {throttled.retry_after_s} s",
        headers={"Retry-After": str(throttled.retry_after_s)},
    )


@router.post(
    "/token",
    responses={
        401: {"description": "incorrect username or password"},
        429: {"description": "too many failed logins: wait for Retry-After seconds"},
    },
)
def login(
    form: Annotated[OAuth2PasswordRequestForm, Depends()],
    session: SessionDep,
    settings: SettingsDep,
    request: Request,
) -> Token:
    limiter: LoginLimiter = request.app.state.login_limiter
    # the peer, or the client a trusted proxy names (ProxyHeadersMiddleware, app.py)
    address = request.client.host if request.client else "unknown"
    account = normalise_username(form.username)
    throttled = limiter.blocked(account, address)
    if throttled is not None:
        log.warning(
            "login throttled",
            extra={"scope": throttled.scope, "retry_after_s": throttled.retry_after_s},
        )
        raise _too_many(throttled)
    name = _printable(form.username)
    user = None
    if name == form.username and len(form.username) <= 64 and len(account) <= 64:
        # any case or width of the name: the key is unique (models.normalise_username)
        user = session.scalars(select(User).where(User.username_key == account)).first()
    password_ok = len(form.password) <= MAX_PASSWORD_LENGTH and verify_password(
        user.password_hash if user else None, form.password
    )
    if user is None or not password_ok or not user.active:
        if user is None:
            reason = "unknown user"
        else:
            reason = "wrong password" if not password_ok else "deactivated"
        target = f"user:{user.id}" if user else None
        failure = limiter.failed(account, address)
        audit.record(
            session,
            user,
            "auth.login_failed",
            target,
            {"username": name, "reason": reason, "address": address},
        )
        if failure.throttled is not None:
            audit.record(
                session,
                user,
                "auth.throttled",
                target,
                {
                    "username": name,
                    "address": address,
                    "scope": failure.throttled.scope,
                    "failures": failure.failures,
                    "retry_after_s": failure.throttled.retry_after_s,
                },
            )
        if failure.account_alert:
            audit.record(
                session,
                user,
                "auth.account_attacked",
                target,
                {
                    "username": name,
                    "failures": limiter.policy.account_alert,
                    "within_s": limiter.policy.memory_s,
                },
            )
        session.commit()
        raise FAILED
    limiter.succeeded(account, address)
    if needs_rehash(user.password_hash):
        user.password_hash = hash_password(form.password)
    act = activity(request.app)
    if act.idle(user):  # the tokens an idle sign-in left behind stay refused
        revoke_tokens(user)
    act.seen(user, session)
    audit.record(session, user, "auth.login", f"user:{user.id}")
    session.commit()
    return Token(access_token=create_access_token(user, settings))


@router.post(
    "/logout",
    status_code=204,
    responses={401: {"description": "the token was already refused (nothing to do)"}},
)
def logout(user: CurrentUser, session: SessionDep) -> Response:
    """Sign out: every token made for this user so far (login, 3D view, streams) is
    refused from now on, on every device (``security.revoke_tokens``). The runtime's
    e-stop listener, which has no database, still takes them to STOP until they expire."""
    revoke_tokens(user)
    audit.record(session, user, "auth.logout", f"user:{user.id}")
    session.commit()
    return Response(status_code=204)
