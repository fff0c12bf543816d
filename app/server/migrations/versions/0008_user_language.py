"""Each account's language: ``users.language`` ("en" | "fr", or NULL for the clinic's).

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-24

A new nullable column with a CHECK constraint; every existing account keeps NULL, so it
sees the clinic's default language (``EXOREHAB_CLINIC_LANGUAGE``) until it chooses one.
The downgrade drops the column (the older schema has no place for the choice).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

LANGUAGES = ("en", "fr")
# Copied, not imported (see 0001): a revision keeps meaning what it meant when written.


def upgrade() -> None:
    listed = ", ".join(f"'{v}'" for v in LANGUAGES)
    with op.batch_alter_table("users") as batch:
        batch.add_column(sa.Column("language", sa.String(length=8), nullable=True))
        batch.create_check_constraint(
            op.f("ck_users_language"), f"language IS NULL OR language IN ({listed})"
        )


def downgrade() -> None:
    with op.batch_alter_table("users") as batch:
        batch.drop_constraint(op.f("ck_users_language"), type_="check")
        batch.drop_column("language")
