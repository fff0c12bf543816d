"""Patient codes unique per therapist: ``(therapist_id, code)`` instead of ``code``.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15

Two clinics' therapists may both call a patient ``PB-001``; with a database-wide
unique code, the second one's 409 told them that someone else had that patient (an
enumeration of other therapists' codes). Every database that satisfies the old
constraint satisfies the new one, so the upgrade only swaps the constraints.

The downgrade restores the database-wide constraint; a database that by then holds the
same code under two therapists is **not** downgraded: it stops with a message naming
the codes, and nothing is changed (rename one of each with SQL first).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


class SharedPatientCodes(RuntimeError):
    pass


def upgrade() -> None:
    with op.batch_alter_table("patients") as batch:
        batch.drop_constraint(op.f("uq_patients_code"), type_="unique")
        batch.create_unique_constraint(
            op.f("uq_patients_therapist_id_code"), ["therapist_id", "code"]
        )


def downgrade() -> None:
    patients = sa.table("patients", sa.column("code", sa.String))
    shared = (
        op.get_bind()
        .execute(
            sa.select(patients.c.code)
            .group_by(patients.c.code)
            .having(sa.func.count() > 1)
            .order_by(patients.c.code)
        )
        .scalars()
        .all()
    )
    if shared:
        raise SharedPatientCodes(
            f"patient codes used by more than one therapist: {', '.join(map(repr, shared))}. "
            "Before revision 0004 a code is unique in the database: rename one of each "
            "(UPDATE patients SET code = ... WHERE id = ...), then downgrade again. "
            "Nothing was changed."
        )
    with op.batch_alter_table("patients") as batch:
        batch.drop_constraint(op.f("uq_patients_therapist_id_code"), type_="unique")
        batch.create_unique_constraint(op.f("uq_patients_code"), ["code"])
