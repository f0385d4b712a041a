from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from service.db import make_engine, upgrade_to_head
from service.models import Base


def test_migrations_run_from_empty_to_head_and_match_the_models(tmp_path):
    url = f"sqlite:///{tmp_path / 'fresh.sqlite'}"
    upgrade_to_head(url)
    engine = make_engine(url)
    with engine.connect() as connection:
        tables = set(inspect(connection).get_table_names())
        assert {
            "experiments",
            "sweeps",
            "status_events",
            "metrics",
            "checkpoints",
            "alembic_version",
        } <= tables
        diff = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    assert diff == []
    upgrade_to_head(url)  # idempotent on an up-to-date database
