"""Passwords (argon2id), bearer tokens (JWT, HS256) and the access dependencies.

- ``hash_password`` / ``verify_password``: argon2-cffi's defaults (argon2id, 64 MiB,
  t=3), so a stolen database is slow to crack. A hash made with older parameters is
  reported by ``needs_rehash`` and replaced at the next login.
- ``check_password_policy``: 12 to 256 characters, and not easy to guess: zxcvbn
  (Dropbox's estimator, its lists of common passwords, words, names and keyboard
  patterns; the user's name counts as a guessable word) must score it at least
  ``MIN_STRENGTH`` (3 of 4: about 10^8 guesses or more). Only the first
  ``STRENGTH_CHARS`` characters are estimated (zxcvbn's own bound: its matching grows
  fast with the length, 1.4 s for 256 characters).
- ``normalise_username`` (defined with the model, ``models``): NFKC then case-folded;
  logins look users up by it, and the database keeps it unique.
- Tokens carry ``sub`` (the user id, as text), ``name``, ``role``, ``tv`` (the user's
  ``token_version``), ``iat`` and ``exp``. Every request reloads the user and refuses a
  token whose ``tv`` is not the user's current one: sign-out, a password change or
  reset, a role change and deactivation bump the version (:func:`revoke_tokens`), so
  every earlier token of that user (login, view and WebSocket tokens alike) is refused
  at once, on every device (sign-out signs out everywhere). The role in the token is
  informational.
- Idle timeout (``EXOREHAB_IDLE_TIMEOUT_MIN``, :class:`Activity`): a user none of whose
  tokens was used for an authenticated request for that long is refused ("signed out
  after N minutes without activity") and their tokens are revoked. Activity is kept in
  memory per user and written to ``users.last_seen_at`` at most every ``flush_s``
  (60 s, or a quarter of the timeout if shorter): no database write per request, and a
  restart or a second process still knows roughly when the user was last seen (at worst
  ``flush_s`` early). Pages following a live session poll the API, so they never time
  out while the session runs (their STOP keeps working).
- ``CurrentUser``: any active user with a valid token; ``AdminUser``: an admin.
  Missing, malformed, expired, revoked or idle tokens are 401 with the reason in words;
  a valid non-admin on an admin endpoint is 403. ``TokenHolder``: the same check, not
  counted as activity (``POST /auth/refresh``: a fresh login token of the same user and
  token version, so it is refused by whatever refuses the old one, and refreshing alone
  never outlives the idle timeout; viewing tokens are refused, as on every API call).
- ``token_user``: the same check for WebSockets, whose token comes as ``?token=``
  (browsers cannot set headers on a WebSocket): the active user, or ``None``. Open
  sockets re-check their token every ``SOCKET_RECHECK_S`` (5 s, :func:`guard_socket`)
  and close with 4401 once it is revoked or idle (at most one period late).
- The runtime's e-stop listener (``app.runtime.estop``) checks signature and expiry
  only: it has no database. A revoked token can still STOP a session there until it
  expires (stopping is always safe); it can start, resume or re-arm nothing, as those
  go through this API.
"""

from __future__ import annotations

import asyncio
import contextlib
import secrets
import threading
from collections.abc import Callable, Coroutine, Sequence
from datetime import datetime, timedelta
from functools import cache
from typing import Annotated, Any

import jwt
from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from fastapi import Depends, HTTPException, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.security import OAuth2PasswordBearer
from starlette.websockets import WebSocketDisconnect, WebSocketState
from zxcvbn import zxcvbn

from .db import SessionDep
from .i18n import current, tr
from .models import User, normalise_username, utcnow
from .schemas import MAX_ID
from .settings import Settings

__all__ = [
    "ALGORITHM",
    "MAX_PASSWORD_LENGTH",
    "MIN_PASSWORD_LENGTH",
    "MIN_STRENGTH",
    "SOCKET_RECHECK_S",
    "TOKEN_URL",
    "Activity",
    "AdminUser",
    "CurrentUser",
    "SessionDep",
    "TokenHolder",
    "activity",
    "check_password_policy",
    "create_access_token",
    "decode_token",
    "guard_socket",
    "hash_password",
    "needs_rehash",
    "normalise_username",
    "revoke_tokens",
    "socket_still_allowed",
    "token_user",
    "verify_password",
]

ALGORITHM = "HS256"
TOKEN_URL = "/api/v1/auth/token"
MIN_PASSWORD_LENGTH = 12
MAX_PASSWORD_LENGTH = 256  # bounds the hashing work a login can ask for

_hasher = PasswordHasher()


@cache
def _dummy_hash() -> str:
    """Verified against when the user does not exist, so that costs the same time."""
    return _hasher.hash(secrets.token_urlsafe(16))


MIN_STRENGTH = 3
"""zxcvbn's score a password needs (0-4; 3: about 10^8 guesses or more)."""
STRENGTH_CHARS = 72
"""Characters of a password that zxcvbn estimates (its own default bound)."""
_zxcvbn_lock = threading.Lock()  # zxcvbn keeps the user inputs in a module global


def check_password_policy(password: str, user_inputs: Sequence[str] = ()) -> None:
    """Raise ``ValueError`` saying what is wrong with a password and what to do.

    ``user_inputs``: words that make it guessable here (the username)."""
    if len(password) < MIN_PASSWORD_LENGTH:
        raise ValueError(tr("password must have at least {n} characters", n=MIN_PASSWORD_LENGTH))
    if len(password) > MAX_PASSWORD_LENGTH:
        raise ValueError(tr("password must have at most {n} characters", n=MAX_PASSWORD_LENGTH))
    if not password.strip():
        raise ValueError(tr("password must not be blank"))
    with _zxcvbn_lock:
        estimate = zxcvbn(password[:STRENGTH_CHARS], user_inputs=list(user_inputs))
    if estimate["score"] < MIN_STRENGTH:
        # zxcvbn's warning is English: a French answer gives the general reason
        why = str(estimate["feedback"].get("warning") or "").rstrip(".")
        if why and current() == "en":
            why = why[:1].lower() + why[1:]
        else:
            why = tr("it follows a common pattern")
        raise ValueError(
            tr(
                "password is too easy to guess ({why}): choose a longer one, e.g. four or "
                "more unrelated words, avoiding common passwords, names, keyboard rows, "
                "repeats and the username",
                why=why,
            )
        )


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


def _claims(user: User, settings: Settings, issued: datetime, minutes: int) -> dict[str, Any]:
    return {
        "sub": str(user.id),
        "name": user.username,  # who pressed STOP, for the runtime's e-stop listener
        "role": user.role,
        "tv": user.token_version,  # refused once the user's version moves on
        "iat": issued,
        "exp": issued + timedelta(minutes=minutes),
        # unique per token (RFC 7519 §4.1.7): without it two tokens made in the same
        # second are the same bytes, and a page cannot tell a refresh from its old token
        "jti": secrets.token_urlsafe(12),
    }


def create_access_token(
    user: User, settings: Settings, *, now: datetime | None = None, minutes: int | None = None
) -> str:
    claims = _claims(
        user, settings, now or utcnow(), settings.token_minutes if minutes is None else minutes
    )
    return jwt.encode(claims, settings.secret, algorithm=ALGORITHM)


VIEW_SCOPE = "view"
"""The ``scope`` claim of a viewing token: it opens one 3D view (its ``target``, e.g.
``sessions/12``), a session's token that session's live stream too (the patient
screen), and nothing else. viser's client shows its server URL in its panel and prints
it to the console, so the URL must not carry the user's full bearer token."""


def create_view_token(user: User, settings: Settings, target: str) -> str:
    """A token that opens only the 3D view ``target`` (``sessions/<id>`` or
    ``exercises/<id>``), for as long as a login token lasts."""
    claims = _claims(user, settings, utcnow(), settings.token_minutes)
    claims.update(scope=VIEW_SCOPE, target=target)
    return jwt.encode(claims, settings.secret, algorithm=ALGORITHM)


def revoke_tokens(user: User) -> None:
    """Refuse every token made for ``user`` so far (the caller commits)."""
    user.token_version += 1


class Activity:
    """When each user last made an authenticated request, for the idle timeout.

    In memory per user; written to ``users.last_seen_at`` when the stored time is
    ``flush_s`` old or more, so a busy user costs one write a minute, not one a request.
    The last activity is the later of the two (another process or a restart sees the
    stored one). ``clock`` is injectable (tests)."""

    def __init__(
        self, idle_minutes: int, clock: Callable[[], datetime] = utcnow, flush_s: float = 60.0
    ) -> None:
        self.timeout = timedelta(minutes=idle_minutes) if idle_minutes > 0 else None
        self.flush = timedelta(seconds=min(flush_s, idle_minutes * 15.0 or flush_s))
        self.clock = clock
        self._seen: dict[int, datetime] = {}
        self._lock = threading.Lock()

    def last(self, user: User) -> datetime | None:
        with self._lock:
            mine = self._seen.get(user.id)
        stored = user.last_seen_at
        if mine is None or stored is None:
            return mine or stored
        return max(mine, stored)

    def idle(self, user: User) -> bool:
        """True when ``user`` has been inactive for longer than the timeout."""
        last = self.last(user)
        return self.timeout is not None and last is not None and self.clock() - last > self.timeout

    def seen(self, user: User, session: Any) -> None:
        """Note an authenticated request of ``user`` now (commits when it writes)."""
        now = self.clock()
        with self._lock:
            self._seen[user.id] = now
        if user.last_seen_at is None or now - user.last_seen_at >= self.flush:
            user.last_seen_at = now
            session.commit()


_activity_lock = threading.Lock()


def activity(app: Any) -> Activity:
    """The app's :class:`Activity` (made at first use from its settings)."""
    with _activity_lock:
        act = getattr(app.state, "activity", None)
        if not isinstance(act, Activity):
            act = app.state.activity = Activity(app.state.settings.idle_timeout_min)
        return act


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


class TokenRefused(Exception):
    """Why a token opens nothing (the 401's message)."""


def authenticate(
    token: str,
    settings: Settings,
    session: Any,
    act: Activity,
    *,
    view_of: str | None = None,
    api: bool = False,
    touch: bool = True,
) -> User:
    """The active user ``token`` belongs to, or :class:`TokenRefused` with the reason.

    ``api``: a REST call (viewing tokens open no API); otherwise a viewing token counts
    only for the 3D view ``view_of`` it was made for. ``touch``: this is the user's
    activity (a request or a socket opening, not a socket's periodic re-check). An idle
    user's tokens are revoked (committed), so they stay refused after a new sign-in."""
    try:
        claims = decode_token(token, settings)
    except jwt.ExpiredSignatureError:
        raise TokenRefused(tr("token expired: sign in again")) from None
    except jwt.InvalidTokenError:
        raise TokenRefused(tr("invalid token")) from None
    scope = claims.get("scope")
    if scope is not None and (
        api or scope != VIEW_SCOPE or view_of is None or claims.get("target") != view_of
    ):
        raise TokenRefused(tr("invalid token"))
    uid = _user_id(claims)
    user = session.get(User, uid) if uid is not None else None
    if user is None or not user.active:
        raise TokenRefused(tr("user unknown or deactivated"))
    if claims.get("tv") != user.token_version:
        raise TokenRefused(tr("signed out (a sign-out, a password or role change): sign in again"))
    if act.idle(user):
        revoke_tokens(user)
        session.commit()
        minutes = settings.idle_timeout_min
        raise TokenRefused(
            tr(
                "signed out after {minutes} minutes without activity: sign in again",
                minutes=minutes,
            )
        )
    if touch:
        act.seen(user, session)
    return user


def token_user(
    token: str,
    settings: Settings,
    session: Any,
    view_of: str | None = None,
    *,
    app: Any = None,
    touch: bool = True,
) -> User | None:
    """The active user a bearer ``token`` belongs to; ``None`` if the token is missing,
    malformed, expired, revoked or idle, or its user is unknown or deactivated
    (``session``: a database session; ``app``: whose :class:`Activity`; without one,
    only the stored last activity counts). A viewing token (:func:`create_view_token`)
    counts only for the 3D view ``view_of`` it was made for."""
    act = activity(app) if app is not None else Activity(settings.idle_timeout_min)
    try:
        return authenticate(token, settings, session, act, view_of=view_of, touch=touch)
    except TokenRefused:
        return None


SOCKET_RECHECK_S = 5.0
"""How often an open WebSocket re-checks its token (a revoked or idle one closes it)."""
SIGNED_OUT = 4401  # the close code of a socket whose token is refused


def socket_still_allowed(app: Any, token: str, view_of: str | None = None) -> bool:
    """Whether an open WebSocket's ``token`` is still good (blocking: run it in a
    thread). Not counted as the user's activity."""
    with app.state.sessionmaker() as db:
        user = token_user(token, app.state.settings, db, view_of, app=app, touch=False)
        return user is not None


async def guard_socket(
    websocket: WebSocket, token: str, view_of: str | None, work: Coroutine[Any, Any, None]
) -> None:
    """Run ``work`` (an accepted socket's stream or relay) until it ends, re-checking
    ``token`` every :data:`SOCKET_RECHECK_S`: once it is refused (revoked, idle, its
    user deactivated), ``work`` is cancelled and the socket closed with 4401. So an
    open socket outlives its token's revocation by at most one period."""
    task = asyncio.ensure_future(work)
    try:
        while True:
            done, _ = await asyncio.wait({task}, timeout=SOCKET_RECHECK_S)
            if done:
                return task.result()
            app = websocket.app
            if not await run_in_threadpool(socket_still_allowed, app, token, view_of):
                break
    finally:
        if not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
    if websocket.client_state == WebSocketState.CONNECTED:
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close(code=SIGNED_OUT, reason=tr("signed out: sign in again"))


def _bearer_user(*, touch: bool) -> Callable[..., User]:
    """The dependency answering the active user of a REST call's bearer token, or 401
    with the reason (:func:`authenticate`, ``api=True``: viewing tokens open no API)."""

    def dependency(
        token: Annotated[str, Depends(oauth2_scheme)],
        session: SessionDep,
        settings: SettingsDep,
        request: Request,
    ) -> User:
        act = activity(request.app)
        try:
            return authenticate(token, settings, session, act, api=True, touch=touch)
        except TokenRefused as e:
            raise _unauthorized(str(e)) from None

    return dependency


get_current_user = _bearer_user(touch=True)
CurrentUser = Annotated[User, Depends(get_current_user)]

get_token_holder = _bearer_user(touch=False)
TokenHolder = Annotated[User, Depends(get_token_holder)]
"""As :data:`CurrentUser`, but the call is not the user's activity: for ``POST
/auth/refresh``, which the dashboard makes by itself, so refreshing never keeps an idle
user signed in (the idle timeout counts the user's own requests only)."""


def get_admin_user(user: CurrentUser) -> User:
    if user.role != "admin":
        raise HTTPException(403, tr("this needs the admin role"))
    return user


AdminUser = Annotated[User, Depends(get_admin_user)]
