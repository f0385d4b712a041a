"""weighting diagnostics: full-precision weights as JSON, signals, final meta-test

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14 23:59:00

`metrics.spsa_weights` was a ';'-joined string of 6-digit numbers; it becomes a JSON list of
floats (the stored rows are converted: their digits are kept, no row is dropped). New
nullable columns hold the per-epoch weighting diagnostics and the final 50-task meta-test;
rows written before this revision keep NULL there.
"""

import json
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

VECTOR = sa.JSON(none_as_null=True)
NEW_COLUMNS = (
    ("mean_surrogate", sa.Float()),
    ("relative_weights", VECTOR),
    ("weight_signal", VECTOR),
    ("weight_signal_corr", sa.Float()),
    ("train_tasks", VECTOR),
    ("final_test_success", sa.Float()),
    ("final_test_return", sa.Float()),
)
metrics = sa.table("metrics", sa.column("id", sa.Integer), sa.column("spsa_weights", sa.Text))


def _rewrite_weights(convert) -> None:
    bind = op.get_bind()
    rows = bind.execute(
        sa.select(metrics.c.id, metrics.c.spsa_weights).where(metrics.c.spsa_weights.is_not(None))
    ).all()
    for row_id, text in rows:
        bind.execute(
            metrics.update().where(metrics.c.id == row_id).values(spsa_weights=convert(text))
        )


def upgrade() -> None:
    _rewrite_weights(lambda text: json.dumps([float(w) for w in text.split(";") if w]))
    with op.batch_alter_table("metrics", schema=None) as batch_op:
        batch_op.alter_column(
            "spsa_weights",
            existing_type=sa.Text(),
            type_=VECTOR,
            existing_nullable=True,
            postgresql_using="spsa_weights::json",
        )
        for name, type_ in NEW_COLUMNS:
            batch_op.add_column(sa.Column(name, type_, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("metrics", schema=None) as batch_op:
        for name, _ in NEW_COLUMNS:
            batch_op.drop_column(name)
        batch_op.alter_column(
            "spsa_weights",
            existing_type=VECTOR,
            type_=sa.Text(),
            existing_nullable=True,
            postgresql_using="spsa_weights::text",
        )
    _rewrite_weights(lambda text: ";".join(repr(w) for w in json.loads(text)))
