"""``/users``: accounts, managed by admins. ``GET /users/me`` and
``POST /users/me/password`` are for everyone.

Users are never deleted (the audit refers to them): they are deactivated. An admin
cannot deactivate or demote themself, and the last active admin cannot be removed.

- Usernames are one account whatever their case or width (``models.normalise_username``,
  unique in the database): ``ADMIN`` beside ``admin`` is 409.
- Passwords follow ``security.check_password_policy`` (length, and not easy to guess,
  the username counting as guessable): 422 on ``password`` saying what to do. It
  applies to a new user, an admin's reset (``PATCH``) and one's own change.
- A password reset or change, a role change and a deactivation revoke every token of
  that user (``security.revoke_tokens``); the audit entry says ``"tokens": "revoked"``.
  Changing one's own password answers a new token, so only the other devices sign out.
- Wrong current passwords there are throttled as sign-ins are, with the same limiter
  and keys (the account and the client address; ``auth.refuse_if_throttled``): 429
  with ``Retry-After``, and the same audit (``user.password_failed`` with the address,
  ``auth.throttled``, ``auth.account_attacked``). A stolen token gets no more guesses
  here than at the sign-in, and the user at their own address is never held back by
  someone else's failures.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, ConfigDict
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from .. import audit
from ..i18n import N_, tr
from ..models import User, normalise_username
from ..schemas import (
    IdPath,
    LimitQuery,
    MyUpdate,
    OffsetQuery,
    Page,
    Password,
    Token,
    UserCreate,
    UserPublic,
    UserUpdate,
)
from ..security import (
    MAX_PASSWORD_LENGTH,
    AdminUser,
    CurrentUser,
    SessionDep,
    SettingsDep,
    check_password_policy,
    create_access_token,
    hash_password,
    revoke_tokens,
    verify_password,
)
from ..validation import InputInvalid
from .auth import TOO_MANY, client_address, count_failure, count_success, refuse_if_throttled

router = APIRouter(prefix="/users", tags=["users"])

NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "no such user"}}


def _password_ok(password: str, username: str, field: str = "password") -> None:
    try:
        check_password_policy(password, [username])
    except ValueError as e:
        raise InputInvalid.one(field, str(e)) from None


@router.get("/me")
def read_me(user: CurrentUser) -> UserPublic:
    return UserPublic.model_validate(user)


@router.patch("/me")
def update_me(body: MyUpdate, user: CurrentUser, session: SessionDep) -> UserPublic:
    """Change one's own preferences: the dashboard's ``language`` ("en", "fr", or
    ``null`` for the clinic's default)."""
    if body.language != user.language:
        before, user.language = user.language, body.language
        audit.record(
            session, user, "user.update", f"user:{user.id}", {"language": [before, body.language]}
        )
        session.commit()
    return UserPublic.model_validate(user)


@router.get("")
def list_users(
    _admin: AdminUser, session: SessionDep, limit: LimitQuery = 100, offset: OffsetQuery = 0
) -> Page[UserPublic]:
    total = session.scalar(select(func.count()).select_from(User)) or 0
    rows = session.scalars(select(User).order_by(User.id).limit(limit).offset(offset)).all()
    return Page(
        items=[UserPublic.model_validate(u) for u in rows], total=total, limit=limit, offset=offset
    )


@router.post("", status_code=201, responses={409: {"description": "username taken"}})
def create_user(body: UserCreate, admin: AdminUser, session: SessionDep) -> UserPublic:
    _password_ok(body.password, body.username)
    taken = HTTPException(
        409, tr("username {name} is taken (names ignore case)", name=repr(body.username))
    )
    key = normalise_username(body.username)
    if session.scalars(select(User.id).where(User.username_key == key)).first():
        raise taken
    user = User(
        username=body.username,
        password_hash=hash_password(body.password),
        role=body.role,
        language=body.language,
    )
    session.add(user)
    try:
        session.flush()
    except IntegrityError:  # the same name created at the same moment
        session.rollback()
        raise taken from None
    audit.record(session, admin, "user.create", f"user:{user.id}", {"role": user.role})
    session.commit()
    return UserPublic.model_validate(user)


@router.get("/{user_id}", responses=NOT_FOUND)
def read_user(user_id: IdPath, _admin: AdminUser, session: SessionDep) -> UserPublic:
    return UserPublic.model_validate(_get(session, user_id))


@router.patch("/{user_id}", responses={**NOT_FOUND, 409: {"description": "refused change"}})
def update_user(
    user_id: IdPath, body: UserUpdate, admin: AdminUser, session: SessionDep
) -> UserPublic:
    user = _get(session, user_id)
    removes_admin = (
        user.role == "admin" and user.active and (body.active is False or body.role == "therapist")
    )
    if removes_admin and user.id == admin.id:
        raise HTTPException(409, tr("you cannot deactivate or demote yourself; ask another admin"))
    if removes_admin:
        admins = session.scalar(
            select(func.count()).select_from(User).where(User.role == "admin", User.active)
        )
        if (admins or 0) <= 1:
            raise HTTPException(409, tr("this is the last active admin"))
    if body.password is not None:
        _password_ok(body.password, user.username)
        user.password_hash = hash_password(body.password)
    changes: dict[str, object] = {}
    if body.role is not None and body.role != user.role:
        changes["role"] = [user.role, body.role]
        user.role = body.role
    if body.active is not None and body.active != user.active:
        changes["active"] = [user.active, body.active]
        user.active = body.active
    if "language" in body.model_fields_set and body.language != user.language:
        changes["language"] = [user.language, body.language]
        user.language = body.language
    if body.password is not None:
        changes["password"] = "changed"
    if {"password", "role"} & changes.keys() or changes.get("active") == [True, False]:
        revoke_tokens(user)  # every earlier token of this user is refused from now on
        changes["tokens"] = "revoked"
    if changes:
        audit.record(session, admin, "user.update", f"user:{user.id}", changes)
    session.commit()
    return UserPublic.model_validate(user)


class PasswordChange(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    current_password: Password
    new_password: Password


@router.post(
    "/me/password",
    responses={
        403: {"description": "the current password is wrong"},
        429: {"description": TOO_MANY},
    },
)
def change_my_password(
    body: PasswordChange,
    user: CurrentUser,
    session: SessionDep,
    settings: SettingsDep,
    request: Request,
) -> Token:
    """Change one's own password (the current one is asked again, throttled as a
    sign-in is). Every earlier token of the user is revoked; the answer is a new token
    for this device."""
    account = user.username_key
    refuse_if_throttled(request, account, N_("wrong current passwords"))
    if len(body.current_password) > MAX_PASSWORD_LENGTH or not verify_password(
        user.password_hash, body.current_password
    ):
        detail = {"address": client_address(request)}
        count_failure(
            request, session, user, account, user.username, "user.password_failed", detail
        )
        raise HTTPException(403, tr("the current password is wrong"))
    count_success(request, account)
    _password_ok(body.new_password, user.username, "new_password")
    user.password_hash = hash_password(body.new_password)
    revoke_tokens(user)
    audit.record(session, user, "user.password", f"user:{user.id}", {"tokens": "revoked"})
    session.commit()
    return Token(access_token=create_access_token(user, settings))


def _get(session: SessionDep, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise HTTPException(404, tr("user {id} not found", id=user_id))
    return user
