import json

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from service.storage.db import make_engine, upgrade_to_head
from service.storage.models import Base


def test_migrations_run_from_empty_to_head_and_match_the_models(database_url):
    url = database_url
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
            "policy_snapshots",
            "alembic_version",
        } <= tables
        diff = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    assert diff == []
    upgrade_to_head(url)  # idempotent on an up-to-date database


def test_upgrading_a_0001_database_keeps_every_metric_row_and_converts_the_weights(
    database_url,
):
    from alembic import command
    from sqlalchemy import text

    from service.storage.db import alembic_config

    url = database_url
    command.upgrade(alembic_config(url), "0001")
    engine = make_engine(url)
    with engine.begin() as connection:
        connection.execute(
            text(
                "INSERT INTO experiments (id, task, algorithm, seed, spec, epochs, status,"
                " cancel_requested, attempts, created_at) VALUES (1, 'reach-v3',"
                " 'maml-spsa-delta', 0, '{}', 2, 'succeeded', false, 1, '2026-12-01 00:00:00')"
            )
        )
        for epoch, weights in ((0, "0.1;0.100012"), (1, None)):
            connection.execute(
                text(
                    "INSERT INTO metrics (experiment_id, epoch, env_steps, train_success_pre,"
                    " train_success_post, train_return_pre, train_return_post, mean_kl, ls_step,"
                    " meta_loss, spsa_weights, sample_seconds, learn_seconds, test_seconds,"
                    " epoch_seconds, recorded_at) VALUES (1, :epoch, 10, 0, 0.5, 1, 2, 0.01, 0,"
                    " -1, :weights, 1, 1, 0, 2, '2026-12-01 00:00:00')"
                ),
                {"epoch": epoch, "weights": weights},
            )
    upgrade_to_head(url)
    from sqlalchemy.orm import Session

    from service.storage.models import MetricRow

    with Session(make_engine(url)) as session:
        rows = session.query(MetricRow).order_by(MetricRow.epoch).all()
        assert [r.epoch for r in rows] == [0, 1]
        assert rows[0].spsa_weights == [0.1, 0.100012] and rows[1].spsa_weights is None
        assert rows[0].train_success_post == 0.5 and rows[0].final_test_success is None
    command.downgrade(alembic_config(url), "0001")
    with make_engine(url).connect() as connection:
        kept = connection.execute(text("SELECT spsa_weights FROM metrics ORDER BY epoch")).all()
    assert [k[0] for k in kept] == ["0.1;0.100012", None]


def test_the_status_column_takes_only_the_five_statuses(database_url):
    import pytest
    from sqlalchemy import text
    from sqlalchemy.exc import IntegrityError

    from service.storage.status import Status

    upgrade_to_head(database_url)
    insert = text(
        "INSERT INTO experiments (task, algorithm, seed, spec, epochs, status,"
        " cancel_requested, attempts, created_at) VALUES ('reach-v3', 'maml', 0, '{}', 2,"
        " :status, false, 0, '2026-12-01 00:00:00')"
    )
    engine = make_engine(database_url)
    for status in Status:
        with engine.begin() as connection:
            connection.execute(insert, {"status": status.value})
    with pytest.raises(IntegrityError), engine.begin() as connection:
        connection.execute(insert, {"status": "sleeping"})
    with engine.connect() as connection:
        count = connection.execute(text("SELECT count(*) FROM experiments")).scalar()
    assert count == len(Status)


def test_the_service_gives_every_experiment_of_an_old_database_its_arm_once(tmp_path):
    """0.1.0's database has no arm column: 0013 adds it, the start-up fills it from each
    stored spec, and the listing shows it without computing it."""
    import shutil
    import sqlite3

    from core.specs.model import ExperimentSpec
    from tests.conftest import ROOT
    from tests.service.conftest import client_for

    shutil.copy(ROOT / "tests" / "fixtures" / "release-0.1.0.sqlite", tmp_path / "metarl.sqlite")
    with client_for(tmp_path) as api:
        listed = {e["id"]: e["arm"] for e in api.get("/experiments").json()["items"]}
    with sqlite3.connect(tmp_path / "metarl.sqlite") as db:
        stored = {
            i: (arm, spec) for i, arm, spec in db.execute("SELECT id, arm, spec FROM experiments")
        }
    assert stored and set(listed) == set(stored)
    for i, (arm, spec) in stored.items():
        assert arm == listed[i] == ExperimentSpec.from_stored(json.loads(spec)).arm
