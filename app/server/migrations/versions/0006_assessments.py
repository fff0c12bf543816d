"""Assessments with the robot: results, the proposed and the accepted range of motion.

Revision ID: 0006
Revises: 0005
Create Date: 2026-02-01

A new table only (nothing existing is copied or changed), so the revision stays
independent of other new columns and can be re-chained onto any later revision. The
downgrade drops the table, and with it the assessments recorded since (the patients'
range of motion they led to stays: it lives on the patient).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

ASSESSMENT_KINDS = ("rom-active", "rom-passive", "strength")
# Copied, not imported (see 0001): a revision keeps meaning what it meant when written.


def upgrade() -> None:
    listed = ", ".join(f"'{v}'" for v in ASSESSMENT_KINDS)
    op.create_table(
        "assessments",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("therapist_id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=True),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("joints", sa.JSON(), nullable=False),
        sa.Column("results", sa.JSON(), nullable=True),
        sa.Column("proposed_lower_deg", sa.JSON(), nullable=True),
        sa.Column("proposed_upper_deg", sa.JSON(), nullable=True),
        sa.Column("accepted_lower_deg", sa.JSON(), nullable=True),
        sa.Column("accepted_upper_deg", sa.JSON(), nullable=True),
        sa.Column("accepted_by", sa.Integer(), nullable=True),
        sa.Column("accepted_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_assessments")),
        sa.ForeignKeyConstraint(
            ["patient_id"], ["patients.id"], name=op.f("fk_assessments_patient_id_patients")
        ),
        sa.ForeignKeyConstraint(
            ["therapist_id"], ["users.id"], name=op.f("fk_assessments_therapist_id_users")
        ),
        sa.ForeignKeyConstraint(
            ["session_id"], ["sessions.id"], name=op.f("fk_assessments_session_id_sessions")
        ),
        sa.ForeignKeyConstraint(
            ["accepted_by"], ["users.id"], name=op.f("fk_assessments_accepted_by_users")
        ),
        sa.CheckConstraint(f"kind IN ({listed})", name=op.f("ck_assessments_kind")),
    )
    op.create_index(op.f("ix_assessments_patient_id"), "assessments", ["patient_id"])
    op.create_index(op.f("ix_assessments_therapist_id"), "assessments", ["therapist_id"])
    op.create_index(op.f("ix_assessments_session_id"), "assessments", ["session_id"])


def downgrade() -> None:
    op.drop_index(op.f("ix_assessments_session_id"), table_name="assessments")
    op.drop_index(op.f("ix_assessments_therapist_id"), table_name="assessments")
    op.drop_index(op.f("ix_assessments_patient_id"), table_name="assessments")
    op.drop_table("assessments")
