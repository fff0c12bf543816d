"""Session events: each session's timeline (start, pause, fault, e-stop, re-arm, ...).

Revision ID: 0002
Revises: 0001
Create Date: 2026-01-10

A new table only, so nothing existing is copied or changed: sessions recorded before
this revision simply have no events (their row still holds the last outcome). The
downgrade drops the table, and with it the timelines recorded since.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

EVENT_KINDS = ("start", "pause", "resume", "fault", "estop", "rearm", "stop", "complete", "abort")
SESSION_STATES = (
    "idle",
    "armed",
    "running",
    "paused",
    "completed",
    "stopped",
    "faulted",
    "aborted",
)
# Copied, not imported (see 0001): a revision keeps meaning what it meant when written.


def _one_of(column: str, values: tuple[str, ...]) -> sa.CheckConstraint:
    listed = ", ".join(f"'{v}'" for v in values)
    return sa.CheckConstraint(f"{column} IN ({listed})", name=op.f(f"ck_session_events_{column}"))


def upgrade() -> None:
    op.create_table(
        "session_events",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.BigInteger(), nullable=True),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("from_state", sa.String(16), nullable=True),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("who", sa.String(64), nullable=True),
        sa.Column("session_t", sa.Float(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_session_events")),
        sa.UniqueConstraint("seq", name=op.f("uq_session_events_seq")),
        sa.ForeignKeyConstraint(
            ["session_id"], ["sessions.id"], name=op.f("fk_session_events_session_id_sessions")
        ),
        _one_of("kind", EVENT_KINDS),
        _one_of("state", SESSION_STATES),
        _one_of("from_state", SESSION_STATES),
    )
    op.create_index(op.f("ix_session_events_session_id"), "session_events", ["session_id"])


def downgrade() -> None:
    op.drop_index(op.f("ix_session_events_session_id"), table_name="session_events")
    op.drop_table("session_events")
