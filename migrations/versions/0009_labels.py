"""names, tags and notes on experiments and sweeps

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-22 04:10:00

Three nullable columns on `experiments` and on `sweeps`: `name`, `tags` (text: ",a,b,",
so that a tag is found with LIKE on SQLite and PostgreSQL alike) and `note`. Every row
written before this revision holds NULL (no name, no tags, no note); nothing stored changes.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLES = ("experiments", "sweeps")


def upgrade() -> None:
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.add_column(sa.Column("name", sa.String(200), nullable=True))
            batch_op.add_column(sa.Column("tags", sa.Text(), nullable=True))
            batch_op.add_column(sa.Column("note", sa.Text(), nullable=True))


def downgrade() -> None:
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            for column in ("note", "tags", "name"):
                batch_op.drop_column(column)
