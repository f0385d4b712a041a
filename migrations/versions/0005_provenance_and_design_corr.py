"""provenance of every claim; the direct update's design diagnostic

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-16 15:00:00

Two nullable columns: `status_events.provenance`, what a pool records when it claims an
experiment (commit, dirty tree, package versions), and `metrics.weight_design_corr`. Rows
written before this revision keep NULL in both; nothing stored changes.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("status_events", schema=None) as batch_op:
        batch_op.add_column(sa.Column("provenance", sa.JSON(none_as_null=True), nullable=True))
    with op.batch_alter_table("metrics", schema=None) as batch_op:
        batch_op.add_column(sa.Column("weight_design_corr", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("metrics", schema=None) as batch_op:
        batch_op.drop_column("weight_design_corr")
    with op.batch_alter_table("status_events", schema=None) as batch_op:
        batch_op.drop_column("provenance")
