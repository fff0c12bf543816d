"""A course of therapy: a patient's diagnosis and affected side; a session's clinical record.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-24

- ``patients``: ``diagnosis`` (text, ``''`` for the patients already there) and
  ``affected_side`` (``left``/``right``/``both``; ``NULL``: not recorded).
- ``sessions``: ``notes`` (``''``), ``pain_before``/``pain_after`` (visual analogue
  scale, 0..10), ``fatigue`` (Borg CR10, 0..10) and the sign-off (``signed_off_by_id``,
  a user; ``signed_off_by``, the username then; ``signed_off_at``). Existing sessions
  have no scores and no sign-off.

New columns only, each with a default or nullable, so the upgrade keeps every row as
it was. The downgrade drops the columns, and with them what was recorded in them since
(notes, scores, sign-offs, diagnoses).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

AFFECTED_SIDES = ("left", "right", "both")
SCORES = ("pain_before", "pain_after", "fatigue")
# Copied, not imported (see 0001): a revision keeps meaning what it meant when written.


def upgrade() -> None:
    listed = ", ".join(f"'{v}'" for v in AFFECTED_SIDES)
    with op.batch_alter_table("patients") as batch:
        batch.add_column(sa.Column("diagnosis", sa.String(200), server_default="", nullable=False))
        batch.add_column(sa.Column("affected_side", sa.String(8), nullable=True))
        batch.create_check_constraint(
            op.f("ck_patients_affected_side"), f"affected_side IN ({listed})"
        )
    with op.batch_alter_table("sessions") as batch:
        batch.add_column(sa.Column("notes", sa.Text(), server_default="", nullable=False))
        for name in SCORES:
            batch.add_column(sa.Column(name, sa.Float(), nullable=True))
            batch.create_check_constraint(op.f(f"ck_sessions_{name}"), f"{name} BETWEEN 0 AND 10")
        batch.add_column(sa.Column("signed_off_by_id", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("signed_off_by", sa.String(64), nullable=True))
        batch.add_column(sa.Column("signed_off_at", sa.DateTime(timezone=True), nullable=True))
        batch.create_foreign_key(
            op.f("fk_sessions_signed_off_by_id_users"), "users", ["signed_off_by_id"], ["id"]
        )


def downgrade() -> None:
    with op.batch_alter_table("sessions") as batch:
        batch.drop_constraint(op.f("fk_sessions_signed_off_by_id_users"), type_="foreignkey")
        for name in SCORES:
            batch.drop_constraint(op.f(f"ck_sessions_{name}"), type_="check")
        for name in ("signed_off_at", "signed_off_by", "signed_off_by_id", *SCORES, "notes"):
            batch.drop_column(name)
    with op.batch_alter_table("patients") as batch:
        batch.drop_constraint(op.f("ck_patients_affected_side"), type_="check")
        batch.drop_column("affected_side")
        batch.drop_column("diagnosis")
