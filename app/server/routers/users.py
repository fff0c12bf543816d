"""``/users``: accounts, managed by admins. ``GET /users/me`` is for everyone.

Users are never deleted (the audit refers to them): they are deactivated. An admin
cannot deactivate or demote themself, and the last active admin cannot be removed.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException
from sqlalchemy import func, select

from .. import audit
from ..models import User
from ..schemas import IdPath, LimitQuery, OffsetQuery, Page, UserCreate, UserPublic, UserUpdate
from ..security import AdminUser, CurrentUser, SessionDep, check_password_policy, hash_password
from ..validation import InputInvalid

router = APIRouter(prefix="/users", tags=["users"])

NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "no such user"}}


def _password_ok(password: str) -> None:
    try:
        check_password_policy(password)
    except ValueError as e:
        raise InputInvalid.one("password", str(e)) from None


@router.get("/me")
def read_me(user: CurrentUser) -> UserPublic:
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
    _password_ok(body.password)
    if session.scalars(select(User.id).where(User.username == body.username)).first():
        raise HTTPException(409, f"username {body.username!r} is taken")
    user = User(username=body.username, password_hash=hash_password(body.password), role=body.role)
    session.add(user)
    session.flush()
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
        raise HTTPException(409, "you cannot deactivate or demote yourself; ask another admin")
    if removes_admin:
        admins = session.scalar(
            select(func.count()).select_from(User).where(User.role == "admin", User.active)
        )
        if (admins or 0) <= 1:
            raise HTTPException(409, "this is the last active admin")
    if body.password is not None:
        _password_ok(body.password)
        user.password_hash = hash_password(body.password)
    changes: dict[str, object] = {}
    if body.role is not None and body.role != user.role:
        changes["role"] = [user.role, body.role]
        user.role = body.role
    if body.active is not None and body.active != user.active:
        changes["active"] = [user.active, body.active]
        user.active = body.active
    if body.password is not None:
        changes["password"] = "changed"
    if changes:
        audit.record(session, admin, "user.update", f"user:{user.id}", changes)
    session.commit()
    return UserPublic.model_validate(user)


def _get(session: SessionDep, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise HTTPException(404, f"user {user_id} not found")
    return user
