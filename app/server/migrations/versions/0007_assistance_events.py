"""Session events of a new kind: ``assistance`` (an assistive session's level changed live).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-24

Only the CHECK constraint on ``session_events.kind`` changes (the table is copied on
SQLite, whose ALTER cannot change a constraint); every row stays as it was. The
downgrade removes the ``assistance`` events (the older schema cannot hold them; the
audit keeps each change, ``session.assistance``) and restores the old constraint.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD_KINDS = ("start", "pause", "resume", "fault", "estop", "rearm", "stop", "complete", "abort")
NEW_KINDS = (*OLD_KINDS, "assistance")
# Copied, not imported (see 0001): a revision keeps meaning what it meant when written.


def _kinds(values: tuple[str, ...]) -> str:
    listed = ", ".join(f"'{v}'" for v in values)
    return f"kind IN ({listed})"


def upgrade() -> None:
    with op.batch_alter_table("session_events") as batch:
        batch.drop_constraint(op.f("ck_session_events_kind"), type_="check")
        batch.create_check_constraint(op.f("ck_session_events_kind"), _kinds(NEW_KINDS))


def downgrade() -> None:
    op.execute(sa.text("DELETE FROM session_events WHERE kind = 'assistance'"))
    with op.batch_alter_table("session_events") as batch:
        batch.drop_constraint(op.f("ck_session_events_kind"), type_="check")
        batch.create_check_constraint(op.f("ck_session_events_kind"), _kinds(OLD_KINDS))
