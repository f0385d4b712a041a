"""The queue and the worker pool on a real database (SQLite and PostgreSQL) and a real Ray."""

import ast
import os
from concurrent.futures import ThreadPoolExecutor

import pytest
from sqlalchemy import func, select

from core.run.experiment import run_in_process
from core.run.metrics import TIMING_COLUMNS
from core.specs.model import ExperimentSpec
from core.specs.presets import TINY_FIELDS
from service.execution.pool import WorkerPool
from service.settings import Settings
from service.storage import queue, submissions
from service.storage.db import make_engine, make_sessionmaker, upgrade_to_head
from service.storage.models import Experiment, MetricRow, StatusEvent
from tests.conftest import ROOT, wait_for
from tests.system.conftest import most_at_once

pytestmark = [pytest.mark.ray]


def database(url: str):
    upgrade_to_head(url)
    return url, make_sessionmaker(make_engine(url))


def enqueue(sessions, n: int, **fields) -> list[int]:
    with sessions() as session:
        ids = [
            submissions.new_experiment(
                session, ExperimentSpec(task="reach-v3", seed=i, **{**TINY_FIELDS, **fields})
            ).id
            for i in range(n)
        ]
        session.commit()
    return ids


def stored_rows(sessions, experiment_id: int) -> list[MetricRow]:
    with sessions() as session:
        return list(
            session.scalars(
                select(MetricRow)
                .where(MetricRow.experiment_id == experiment_id)
                .order_by(MetricRow.epoch)
            )
        )


def assert_the_numbers_of_a_run_alone(rows: list[MetricRow], spec: ExperimentSpec) -> None:
    """Every column but the timings equals that of the spec run alone, in this process."""
    for row, expected in zip(rows, run_in_process(spec), strict=True):
        for name, value in expected.to_row().items():
            if name not in TIMING_COLUMNS:
                assert getattr(row, name) == value, (spec.seed, row.epoch, name)


def test_claims_are_atomic_across_connections(database_url):
    url, sessions = database(database_url)
    ids = enqueue(sessions, 30)

    def claim_all(worker: int) -> list[int]:
        own = make_sessionmaker(make_engine(url))  # a connection of its own, like another pool
        claimed = []
        while True:
            with own() as session:
                experiment = queue.claim_next(session, f"w{worker}", lease_seconds=60)
            if experiment is None:
                return claimed
            claimed.append(experiment.id)

    with ThreadPoolExecutor(12) as pool:
        claimed = [i for part in pool.map(claim_all, range(12)) for i in part]
    assert sorted(claimed) == ids
    with sessions() as session:
        running = session.scalar(select(func.count()).where(StatusEvent.status == "running"))
        assert running == 30


# On PostgreSQL, slow: test_claims_are_atomic_across_connections[postgresql] and
# tests/system/test_postgres.py (two worker processes, one killed) cover it in CI.
@pytest.mark.parametrize(
    "database_url", ["sqlite", pytest.param("postgresql", marks=pytest.mark.slow)], indirect=True
)
def test_two_worker_pools_on_one_database_never_run_the_same_experiment(
    local_ray, database_url, tmp_path
):
    url, _ = database(database_url)
    settings = Settings(
        data_dir=tmp_path, max_running=1, rollout_workers=1, poll_seconds=0.1, heartbeat_seconds=0.5
    )
    pools = [
        WorkerPool(settings, make_sessionmaker(make_engine(url)), worker_id=name)
        for name in ("pool-a", "pool-b")
    ]
    sessions = make_sessionmaker(make_engine(url))
    ids = enqueue(sessions, 6, eval_every=0)
    for pool in pools:
        pool.start()
    try:

        def all_done():
            with sessions() as session:
                statuses = session.scalars(select(Experiment.status)).all()
            return all(s == "succeeded" for s in statuses)

        wait_for(all_done, timeout=600, interval=0.5, what="both pools to drain the queue")
    finally:
        for pool in pools:
            pool.stop()
    with sessions() as session:
        claims = session.execute(
            select(StatusEvent.experiment_id, StatusEvent.worker_id).where(
                StatusEvent.status == "running"
            )
        ).all()
        assert sorted(e for e, _ in claims) == ids  # each claimed exactly once
        assert {w for _, w in claims} == {"pool-a", "pool-b"}
        rows = session.execute(select(MetricRow.experiment_id, MetricRow.epoch)).all()
        assert sorted(rows) == sorted((i, e) for i in ids for e in range(2))


def test_a_failing_database_write_reruns_the_epoch_and_loses_nothing(
    local_ray, database_url, tmp_path
):
    """Fault injection: the second epoch's INSERT into metrics fails once (as a full disk)."""
    from sqlalchemy import event
    from sqlalchemy.exc import OperationalError

    url, _ = database(database_url)
    engine = make_engine(url)
    inserts, failed = [], []

    @event.listens_for(engine, "before_cursor_execute")
    def full_disk(conn, cursor, statement, parameters, context, executemany):
        if statement.startswith("INSERT INTO metrics"):
            inserts.append(statement)
            if len(inserts) == 2 and not failed:  # epoch 1's row, once
                failed.append(statement)
                raise OperationalError(statement, parameters, Exception("database or disk is full"))

    sessions = make_sessionmaker(engine)
    fields = {**TINY_FIELDS, "epochs": 3, "eval_every": 0}
    (experiment_id,) = enqueue(sessions, 1, **fields)
    settings = Settings(
        data_dir=tmp_path, max_running=1, rollout_workers=1, poll_seconds=0.1, heartbeat_seconds=0.5
    )
    pool = WorkerPool(settings, sessions, worker_id="pool-f")
    pool.start()
    try:

        def done():
            with sessions() as session:
                return session.get(Experiment, experiment_id).status == "succeeded"

        wait_for(done, timeout=600, interval=0.5, what="the experiment to finish")
    finally:
        pool.stop()
    assert failed, "the fault was never injected"
    with sessions() as session:
        experiment = session.get(Experiment, experiment_id)
        reasons = [(e.status, e.reason) for e in experiment.events]
        assert ("queued", next(r for s, r in reasons if "database write failed" in r)) in reasons
        assert experiment.attempts == 1  # the fault did not spend an attempt
    rows = stored_rows(sessions, experiment_id)
    assert [r.epoch for r in rows] == [0, 1, 2]
    assert_the_numbers_of_a_run_alone(rows, ExperimentSpec(task="reach-v3", seed=0, **fields))


def test_two_experiments_sharing_the_cpus_run_together_and_give_the_rows_they_give_alone(
    local_ray, tmp_path
):
    """`experiments_per_cpu: 2` on 2 CPUs: 2 experiments of 2 rollout actors each hold half
    a CPU per actor, so both run at once, and each one's metric rows are those of the same
    spec run alone, in one process."""
    _, sessions = database(f"sqlite:///{tmp_path / 'shared.sqlite'}")
    fields = {**TINY_FIELDS, "epochs": 3, "eval_every": 2, "max_episode_steps": 100}
    ids = enqueue(sessions, 2, **fields)
    settings = Settings(
        data_dir=tmp_path, poll_seconds=0.1, heartbeat_seconds=0.5, experiments_per_cpu=2
    )
    assert settings.max_running == "auto"
    pool = WorkerPool(settings, sessions, worker_id="pool-shared")
    assert pool.slot_count() == 2
    pool.start()
    try:

        def both_done():
            with sessions() as session:
                statuses = session.scalars(select(Experiment.status)).all()
            assert "failed" not in statuses, statuses
            return statuses == ["succeeded", "succeeded"]

        wait_for(both_done, timeout=600, interval=0.5, what="both experiments to finish")
    finally:
        pool.stop()
    with sessions() as session:
        experiments = [session.get(Experiment, i) for i in ids]
        assert most_at_once([(e.started_at, e.finished_at) for e in experiments]) == 2
    for seed, experiment_id in enumerate(ids):
        rows = stored_rows(sessions, experiment_id)
        alone = ExperimentSpec(task="reach-v3", seed=seed, **fields)
        assert_the_numbers_of_a_run_alone(rows, alone)


def test_the_worker_process_gets_the_services_settings_whole(monkeypatch, tmp_path):
    """The supervisor hands its settings to `metarl worker` as one object: one given in code
    (here the lease) reaches the worker, whatever METARL_* says, and its flags still win."""
    from service.settings import WHOLE_SETTINGS, settings_here

    given = Settings(data_dir=tmp_path, lease_seconds=7.5, heartbeat_seconds=0.5, max_running=3)
    monkeypatch.setenv(WHOLE_SETTINGS, given.model_dump_json())
    monkeypatch.setenv("METARL_LEASE_SECONDS", "99")
    got = settings_here(max_running=1)
    assert got == given.model_copy(update={"max_running": 1})
    assert WHOLE_SETTINGS not in os.environ  # nothing the worker starts inherits it
    assert settings_here().lease_seconds == 99  # without it: the environment's


def test_every_change_of_status_is_one_of_the_declared_moves():
    """MOVES is the state machine: a final status is left only by a retry, every status is
    reached from queued, and every UPDATE of queue.py that sets a status takes its WHERE from
    it (`moving`), so no write can move an experiment along an undeclared edge."""
    from service.storage.status import FINAL_STATUSES, MOVES, Status

    for name, move in MOVES.items():
        assert name == "retry" or not move.sources & FINAL_STATUSES, name
    reached, frontier = {Status.QUEUED}, {Status.QUEUED}
    while frontier:
        frontier = {t for s, ts in MOVES.values() if s & frontier for t in ts} - reached
        reached |= frontier
    assert reached == set(Status)
    tree = ast.parse((ROOT / "service" / "storage" / "queue.py").read_text())
    status_writes = [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "values"
        and any(k.arg in ("status", None) for k in node.keywords)  # None: **values
    ]
    assert len(status_writes) == 5  # claim, leave running (finish, release), retry, cancel, expire
    for write in status_writes:
        calls = [
            n.func.id
            for n in ast.walk(write.func)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
        ]
        assert "moving" in calls, ast.unparse(write)[:200]
    with pytest.raises(AssertionError):
        queue.moving("retry", Status.RUNNING)  # not a target of that move
