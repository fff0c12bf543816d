"""Initial schema: users, patients, exercises, sessions and the append-only audit.

Revision ID: 0001
Revises:
Create Date: 2025-01-01

The audit is protected by triggers as well as by the ORM: on SQLite ``RAISE(ABORT)``
triggers before UPDATE and DELETE; on PostgreSQL a trigger function refusing UPDATE,
DELETE and TRUNCATE. Dropping the table (downgrade) is still possible.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

ROLES = ("admin", "therapist")
ARM_SIDES = ("right", "left")
EXERCISE_KINDS = ("joint", "cartesian")
MODES = ("passive", "active", "assistive")
CLOCKS = ("realtime", "fast")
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
# The values are copied, not imported: a revision must keep meaning what it meant when
# written, whatever the models say later.

_AUDIT_MESSAGE = "audit is append-only"
_PG_FUNCTION = f"""
CREATE FUNCTION audit_append_only() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    RAISE EXCEPTION '{_AUDIT_MESSAGE}: % refused', TG_OP;
END;
$$
"""


def _one_of(table: str, column: str, values: tuple[str, ...]) -> sa.CheckConstraint:
    listed = ", ".join(f"'{v}'" for v in values)
    return sa.CheckConstraint(f"{column} IN ({listed})", name=op.f(f"ck_{table}_{column}"))


def _json() -> sa.JSON:
    return sa.JSON()


def upgrade() -> None:
    op.create_table(
        "users",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("username", sa.String(64), nullable=False),
        sa.Column("password_hash", sa.String(255), nullable=False),
        sa.Column("role", sa.String(16), nullable=False),
        sa.Column("active", sa.Boolean(), server_default=sa.true(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_users")),
        sa.UniqueConstraint("username", name=op.f("uq_users_username")),
        _one_of("users", "role", ROLES),
    )
    op.create_table(
        "patients",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("code", sa.String(32), nullable=False),
        sa.Column("height_m", sa.Float(), nullable=False),
        sa.Column("mass_kg", sa.Float(), nullable=False),
        sa.Column("arm_side", sa.String(8), nullable=False),
        sa.Column("upper_arm_m", sa.Float(), nullable=True),
        sa.Column("forearm_m", sa.Float(), nullable=True),
        sa.Column("rom_lower_deg", _json(), nullable=False),
        sa.Column("rom_upper_deg", _json(), nullable=False),
        sa.Column("mas_level", sa.Integer(), nullable=False),
        sa.Column("notes", sa.Text(), server_default="", nullable=False),
        sa.Column("therapist_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_patients")),
        sa.UniqueConstraint("code", name=op.f("uq_patients_code")),
        sa.ForeignKeyConstraint(
            ["therapist_id"], ["users.id"], name=op.f("fk_patients_therapist_id_users")
        ),
        _one_of("patients", "arm_side", ARM_SIDES),
        sa.CheckConstraint("mas_level BETWEEN 0 AND 4", name=op.f("ck_patients_mas_level")),
    )
    op.create_index(op.f("ix_patients_therapist_id"), "patients", ["therapist_id"])
    op.create_table(
        "exercises",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("slug", sa.String(64), nullable=False),
        sa.Column("name", sa.String(128), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("builtin", sa.Boolean(), server_default=sa.false(), nullable=False),
        sa.Column("description", sa.Text(), server_default="", nullable=False),
        sa.Column("definition", _json(), nullable=False),
        sa.Column("owner_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_exercises")),
        sa.UniqueConstraint("slug", name=op.f("uq_exercises_slug")),
        sa.ForeignKeyConstraint(
            ["owner_id"], ["users.id"], name=op.f("fk_exercises_owner_id_users")
        ),
        _one_of("exercises", "kind", EXERCISE_KINDS),
    )
    op.create_index(op.f("ix_exercises_owner_id"), "exercises", ["owner_id"])
    op.create_table(
        "sessions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("therapist_id", sa.Integer(), nullable=False),
        sa.Column("mode", sa.String(16), nullable=False),
        sa.Column("exercises", _json(), nullable=False),
        sa.Column("controller", sa.String(64), nullable=False),
        sa.Column("gains", _json(), nullable=False),
        sa.Column("plant", _json(), nullable=False),
        sa.Column("clock", sa.String(16), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("fault", sa.Text(), nullable=True),
        sa.Column("exercise_index", sa.Integer(), server_default="0", nullable=False),
        sa.Column("repetition", sa.Integer(), server_default="0", nullable=False),
        sa.Column("progress", sa.Float(), server_default="0", nullable=False),
        sa.Column("loop_health", _json(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("metrics", _json(), nullable=True),
        sa.Column("telemetry_path", sa.String(512), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_sessions")),
        sa.ForeignKeyConstraint(
            ["patient_id"], ["patients.id"], name=op.f("fk_sessions_patient_id_patients")
        ),
        sa.ForeignKeyConstraint(
            ["therapist_id"], ["users.id"], name=op.f("fk_sessions_therapist_id_users")
        ),
        _one_of("sessions", "mode", MODES),
        _one_of("sessions", "clock", CLOCKS),
        _one_of("sessions", "state", SESSION_STATES),
    )
    op.create_index(op.f("ix_sessions_patient_id"), "sessions", ["patient_id"])
    op.create_index(op.f("ix_sessions_therapist_id"), "sessions", ["therapist_id"])
    op.create_index(op.f("ix_sessions_state"), "sessions", ["state"])
    op.create_table(
        "audit",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("t", sa.DateTime(timezone=True), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=True),
        sa.Column("action", sa.String(64), nullable=False),
        sa.Column("target", sa.String(128), nullable=True),
        sa.Column("detail", _json(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_audit")),
        sa.ForeignKeyConstraint(["user_id"], ["users.id"], name=op.f("fk_audit_user_id_users")),
    )
    op.create_index(op.f("ix_audit_t"), "audit", ["t"])
    op.create_index(op.f("ix_audit_user_id"), "audit", ["user_id"])
    op.create_index(op.f("ix_audit_action"), "audit", ["action"])
    _create_audit_triggers()


def downgrade() -> None:
    _drop_audit_triggers()
    op.drop_table("audit")
    op.drop_table("sessions")
    op.drop_table("exercises")
    op.drop_table("patients")
    op.drop_table("users")


def _create_audit_triggers() -> None:
    dialect = op.get_bind().dialect.name
    if dialect == "sqlite":
        for event in ("UPDATE", "DELETE"):
            op.execute(
                f"CREATE TRIGGER audit_no_{event.lower()} BEFORE {event} ON audit "
                f"BEGIN SELECT RAISE(ABORT, '{_AUDIT_MESSAGE}: {event} refused'); END"
            )
    elif dialect == "postgresql":
        op.execute(_PG_FUNCTION)
        op.execute(
            "CREATE TRIGGER audit_no_update_delete BEFORE UPDATE OR DELETE ON audit "
            "FOR EACH ROW EXECUTE FUNCTION audit_append_only()"
        )
        op.execute(
            "CREATE TRIGGER audit_no_truncate BEFORE TRUNCATE ON audit "
            "FOR EACH STATEMENT EXECUTE FUNCTION audit_append_only()"
        )
    # Other backends: the ORM guard only (see models.AuditEntry).


def _drop_audit_triggers() -> None:
    dialect = op.get_bind().dialect.name
    if dialect == "sqlite":
        op.execute("DROP TRIGGER IF EXISTS audit_no_update")
        op.execute("DROP TRIGGER IF EXISTS audit_no_delete")
    elif dialect == "postgresql":
        op.execute("DROP TRIGGER IF EXISTS audit_no_update_delete ON audit")
        op.execute("DROP TRIGGER IF EXISTS audit_no_truncate ON audit")
        op.execute("DROP FUNCTION IF EXISTS audit_append_only()")
