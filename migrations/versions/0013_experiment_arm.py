"""an experiment's arm, stored at submission

Revision ID: 0013
Revises: 0012
Create Date: 2026-12-25 13:30:00

A nullable `arm` on `experiments` (the algorithm with its weighting options,
`ExperimentSpec.arm`), written when an experiment is submitted, so a listing reads it rather
than validating every listed spec to compute it. Rows stored before this revision hold NULL
until the service's start-up fills them from their specs (`submissions.fill_arms`): the
arm is a rule of today's code, which a migration, stating the schema of its own day, does
not import. Nothing stored changes.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0013"
down_revision: str | None = "0012"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("experiments", schema=None) as batch_op:
        batch_op.add_column(sa.Column("arm", sa.String(200), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("experiments", schema=None) as batch_op:
        batch_op.drop_column("arm")
