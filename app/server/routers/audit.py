"""``GET /audit``: the audit log, newest first, admins only, paginated and filterable."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import func, select

from ..models import AuditEntry
from ..schemas import MAX_ID, AuditPublic, LimitQuery, OffsetQuery, Page
from ..security import AdminUser, SessionDep

router = APIRouter(prefix="/audit", tags=["audit"])


@router.get("")
def list_audit(
    _admin: AdminUser,
    session: SessionDep,
    limit: LimitQuery = 100,
    offset: OffsetQuery = 0,
    action: Annotated[str | None, Query(max_length=64, pattern=r"^[a-z0-9_.]+$")] = None,
    user_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
) -> Page[AuditPublic]:
    query = select(AuditEntry)
    if action is not None:
        query = query.where(AuditEntry.action == action)
    if user_id is not None:
        query = query.where(AuditEntry.user_id == user_id)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(AuditEntry.id.desc()).limit(limit).offset(offset)).all()
    return Page(
        items=[AuditPublic.model_validate(r) for r in rows], total=total, limit=limit, offset=offset
    )
