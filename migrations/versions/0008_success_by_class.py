"""per-class success of the task sets (ML10, ML45)

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-16 21:00:00

Three nullable JSON columns on `metrics`: `train_success_by_class`, `test_success_by_class`
and `final_test_success_by_class`. ML1 rows, and every row written before this revision,
hold NULL; nothing stored changes.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

COLUMNS = ("train_success_by_class", "test_success_by_class", "final_test_success_by_class")


def upgrade() -> None:
    with op.batch_alter_table("metrics", schema=None) as batch_op:
        for name in COLUMNS:
            batch_op.add_column(sa.Column(name, sa.JSON(none_as_null=True), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("metrics", schema=None) as batch_op:
        for name in reversed(COLUMNS):
            batch_op.drop_column(name)
