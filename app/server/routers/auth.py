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
``POST /users/me/password`` throttles wrong *current* passwords with the same limiter
and the same keys (:func:`refuse_if_throttled`, :func:`count_failure`): a stolen token
gets no more guesses there than at the sign-in, and the two share one budget.

``POST /auth/refresh``: a valid login token in, a fresh one (same user, same token
version, a new ``exp``) out, audited as ``auth.refresh`` as the sign-in is audited. It
refuses what every API call refuses (expired, revoked, idle, deactivated, a viewing
token) and is not counted as activity (``security.TokenHolder``), so it outlives
neither a revocation nor the idle timeout.
"""

from __future__ import annotations

import logging
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from fastapi.security import OAuth2PasswordRequestForm
from sqlalchemy import select
from sqlalchemy.orm import Session

from .. import audit
from ..i18n import N_, tr
from ..models import User
from ..ratelimit import LoginLimiter, Throttled
from ..schemas import Token, clean_text
from ..security import (
    MAX_PASSWORD_LENGTH,
    CurrentUser,
    SessionDep,
    SettingsDep,
    TokenHolder,
    activity,
    create_access_token,
    hash_password,
    needs_rehash,
    normalise_username,
    revoke_tokens,
    verify_password,
)

router = APIRouter(prefix="/auth", tags=["auth"])


def _failed() -> HTTPException:
    return HTTPException(
        401, tr("incorrect username or password"), headers={"WWW-Authenticate": "Bearer"}
    )


log = logging.getLogger("exorehab.auth")


def _printable(username: str) -> str:
    """The attempted username as it may be stored in the audit (bounded, valid text)."""
    try:
        return clean_text(username)[:64]
    except ValueError:
        return username.encode("utf-8", "replace").decode("utf-8").replace("\x00", "?")[:64]


def _too_many(throttled: Throttled, attempts: str) -> HTTPException:
    template = (
        N_("too many {attempts} for this account from this address: try again in {wait} s")
        if throttled.scope == "account"
        else N_("too many {attempts} from this address: try again in {wait} s")
    )
    return HTTPException(
        429,
        tr(template, attempts=tr(attempts), wait=throttled.retry_after_s),
        headers={"Retry-After": str(throttled.retry_after_s)},
    )


TOO_MANY = "too many failed attempts: wait for Retry-After seconds"


def client_address(request: Request) -> str:
    """The peer, or the client a trusted proxy names (ProxyHeadersMiddleware, app.py)."""
    return request.client.host if request.client else "unknown"


def _limiter(request: Request) -> LoginLimiter:
    limiter: LoginLimiter = request.app.state.login_limiter
    return limiter


def refuse_if_throttled(request: Request, account: str, attempts: str) -> None:
    """429 with ``Retry-After`` when ``account`` (normalised) must wait from this
    client's address; asked before any password is checked. ``attempts`` names them
    in the answer ("failed sign-ins")."""
    throttled = _limiter(request).blocked(account, client_address(request))
    if throttled is not None:
        log.warning(
            "throttled: %s",
            attempts,
            extra={"scope": throttled.scope, "retry_after_s": throttled.retry_after_s},
        )
        raise _too_many(throttled, attempts)


def count_failure(
    request: Request,
    session: Session,
    user: User | None,
    account: str,
    name: str,
    action: str,
    detail: dict[str, Any],
) -> None:
    """Count a wrong password for ``account`` from this client's address and audit it:
    the failure (``action``, ``detail``), the delay or hold it starts
    (``auth.throttled``) and an account failing from everywhere
    (``auth.account_attacked``); commits. ``name``: the account as the audit shows it."""
    limiter = _limiter(request)
    address = client_address(request)
    failure = limiter.failed(account, address)
    target = f"user:{user.id}" if user else None
    audit.record(session, user, action, target, detail)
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


def count_success(request: Request, account: str) -> None:
    """The right password for ``account`` from this address: its failures are forgotten."""
    _limiter(request).succeeded(account, client_address(request))


@router.post(
    "/token",
    responses={
        401: {"description": "incorrect username or password"},
        429: {"description": TOO_MANY},
    },
)
def login(
    form: Annotated[OAuth2PasswordRequestForm, Depends()],
    session: SessionDep,
    settings: SettingsDep,
    request: Request,
) -> Token:
    account = normalise_username(form.username)
    refuse_if_throttled(request, account, N_("failed sign-ins"))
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
        detail = {"username": name, "reason": reason, "address": client_address(request)}
        count_failure(request, session, user, account, name, "auth.login_failed", detail)
        raise _failed()
    count_success(request, account)
    if needs_rehash(user.password_hash):
        user.password_hash = hash_password(form.password)
    act = activity(request.app)
    if act.idle(user):  # the tokens an idle sign-in left behind stay refused
        revoke_tokens(user)
    act.seen(user, session)
    audit.record(session, user, "auth.login", f"user:{user.id}")
    session.commit()
    return Token(access_token=create_access_token(user, settings))


@router.post("/refresh")
def refresh(user: TokenHolder, session: SessionDep, settings: SettingsDep) -> Token:
    """A fresh token for the bearer's user (same token version, ``token_minutes`` from
    now), so an active dashboard is not signed out at its token's expiry. Refused (401,
    the reason in words) as every API call refuses: expired, revoked (sign-out, a
    password or role change), idle, a deactivated user, a 3D-view token. Not counted as
    activity: only the user's own requests keep the idle timeout away."""
    audit.record(session, user, "auth.refresh", f"user:{user.id}")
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
