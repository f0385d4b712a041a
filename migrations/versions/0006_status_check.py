"""experiments.status constrained to the five statuses of service.storage.models.Status

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-16 16:00:00

A CHECK constraint; every status the service has ever written is one of the five, so no row
changes (SQLite rebuilds the table in batch mode, rows and indexes included).
"""

from collections.abc import Sequence

from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# Written out, not imported: a migration states the schema of its own day.
STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")


def upgrade() -> None:
    with op.batch_alter_table("experiments", schema=None) as batch_op:
        batch_op.create_check_constraint(
            "ck_experiments_status", "status IN (" + ", ".join(f"'{s}'" for s in STATUSES) + ")"
        )


def downgrade() -> None:
    with op.batch_alter_table("experiments", schema=None) as batch_op:
        batch_op.drop_constraint("ck_experiments_status", type_="check")
