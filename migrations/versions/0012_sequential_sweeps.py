"""sequential sweeps: a sweep's design and the answer that stopped it

Revision ID: 0012
Revises: 0011
Create Date: 2026-12-25 06:00:00

Four nullable columns on `sweeps`: `design` (a sequential sweep's looks and bounds, JSON),
`verdict`, `verdict_pairs` and `decided_at` (the answer that stopped it, after how many pairs,
when). Every sweep made before this revision has no stopping rule and holds NULL; nothing
stored changes.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0012"
down_revision: str | None = "0011"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

COLUMNS = (
    ("design", sa.JSON(none_as_null=True)),
    ("verdict", sa.String(16)),
    ("verdict_pairs", sa.Integer()),
    ("decided_at", sa.DateTime()),
)


def upgrade() -> None:
    with op.batch_alter_table("sweeps", schema=None) as batch_op:
        for name, kind in COLUMNS:
            batch_op.add_column(sa.Column(name, kind, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("sweeps", schema=None) as batch_op:
        for name, _ in reversed(COLUMNS):
            batch_op.drop_column(name)
