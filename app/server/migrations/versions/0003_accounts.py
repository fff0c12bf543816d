"""Accounts: usernames unique whatever their case, a token version, the last activity.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15

- ``users.username_key``: NFKC then case-folded ``username``, unique (``ADMIN`` beside
  ``admin`` is refused from now on). Filled from the existing names; a database that
  already holds names differing only by case or width is **not** migrated: the upgrade
  stops with a message naming them, and nothing is changed (rename or deactivate one of
  each pair with SQL first, then upgrade again; which account to keep is a person's
  decision, not the migration's).
- ``users.token_version`` (0): carried in every token as ``tv``; tokens made before
  this revision carry none, so everyone signs in again after the upgrade.
- ``users.last_seen_at`` (null): the idle timeout's record of the last activity.

The downgrade drops the three columns (the data they hold is derived or transient).
"""

from __future__ import annotations

import unicodedata
from collections import defaultdict
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _key(username: str) -> str:
    # Copied, not imported (see 0001): app.server.models.normalise_username as of now.
    return unicodedata.normalize("NFKC", username).casefold()


class DuplicateUsernames(RuntimeError):
    pass


def upgrade() -> None:
    conn = op.get_bind()
    users = sa.table("users", sa.column("id", sa.Integer), sa.column("username", sa.String))
    rows = conn.execute(sa.select(users.c.id, users.c.username).order_by(users.c.id)).all()
    by_key: dict[str, list[str]] = defaultdict(list)
    for _id, name in rows:
        by_key[_key(name)].append(name)
    clashes = [names for names in by_key.values() if len(names) > 1]
    if clashes:
        listed = "; ".join(", ".join(repr(n) for n in names) for names in clashes)
        raise DuplicateUsernames(
            f"usernames that differ only by case or width: {listed}. From revision 0003 "
            "they would be one account: rename one of each group (UPDATE users SET "
            "username = ... WHERE id = ...), then upgrade again. Nothing was changed."
        )
    with op.batch_alter_table("users") as batch:
        batch.add_column(sa.Column("username_key", sa.String(64), nullable=True))
        batch.add_column(
            sa.Column("token_version", sa.Integer(), server_default="0", nullable=False)
        )
        batch.add_column(sa.Column("last_seen_at", sa.DateTime(timezone=True), nullable=True))
    keyed = sa.table("users", sa.column("id", sa.Integer), sa.column("username_key", sa.String))
    for uid, name in rows:
        conn.execute(sa.update(keyed).where(keyed.c.id == uid).values(username_key=_key(name)))
    with op.batch_alter_table("users") as batch:
        batch.alter_column("username_key", existing_type=sa.String(64), nullable=False)
        batch.create_unique_constraint(op.f("uq_users_username_key"), ["username_key"])


def downgrade() -> None:
    with op.batch_alter_table("users") as batch:
        batch.drop_constraint(op.f("uq_users_username_key"), type_="unique")
        batch.drop_column("last_seen_at")
        batch.drop_column("token_version")
        batch.drop_column("username_key")
