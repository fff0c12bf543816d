"""The append-only audit log: ``record`` is the only way in; nothing updates or deletes.

An entry is added to the caller's ORM session, so it commits (or rolls back) together
with the change it describes. Details never hold passwords, and hold patient data only
where the change itself is the point (a range-of-motion edit records the old and new
limits); free-text notes are never copied.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from .models import AuditEntry, User

__all__ = ["record"]


def record(
    session: Session,
    user: User | None,
    action: str,
    target: str | None = None,
    detail: dict[str, Any] | None = None,
) -> AuditEntry:
    """Add an audit entry for ``action`` by ``user`` (``None``: the system or the CLI)."""
    entry = AuditEntry(
        user_id=None if user is None else user.id, action=action, target=target, detail=detail
    )
    session.add(entry)
    return entry
