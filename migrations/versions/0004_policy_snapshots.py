"""policy snapshots: theta after every meta-tested epoch, for /policy?epoch=

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 07:00:00

A new table; nothing stored before changes. Runs trained before the upgrade have no
snapshots, only their latest checkpoint, which `/policy` serves as before.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "policy_snapshots",
        sa.Column("experiment_id", sa.Integer(), sa.ForeignKey("experiments.id"), nullable=False),
        sa.Column("epoch", sa.Integer(), nullable=False),
        sa.Column("theta", sa.LargeBinary(), nullable=False),
        sa.PrimaryKeyConstraint("experiment_id", "epoch"),
    )


def downgrade() -> None:
    op.drop_table("policy_snapshots")
