"""Nothing lost: kill -9, SIGTERM, a frozen worker pool, write protection, fuzzed input."""

import os
import signal
import sqlite3
import time

import httpx
import pytest

from core.run.experiment import run_in_process
from core.run.metrics import TIMING_COLUMNS
from core.specs.model import ExperimentSpec
from core.specs.presets import TINY_FIELDS
from tests.conftest import wait_for
from tests.system.conftest import Server, metarl

pytestmark = [pytest.mark.subprocess, pytest.mark.ray]

FIELDS = {
    **TINY_FIELDS,
    # longer than the tiny spec, so that faults land in the middle of a run
    "task": "reach-v3",
    "algorithm": "maml-spsa-track",
    "seed": 7,
    "epochs": 5,
    "episodes_per_task": 2,
    "max_episode_steps": 150,
    "eval_every": 3,
    "weighting": {"warmup_epochs": 1},
}
FAST_LEASE = {"METARL_LEASE_SECONDS": "6", "METARL_HEARTBEAT_SECONDS": "1"}


@pytest.fixture(scope="module")
def reference():
    """The same experiment run uninterrupted, in-process."""
    return [without_timings(m.to_row()) for m in run_in_process(ExperimentSpec(**FIELDS))]


def without_timings(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMING_COLUMNS}


def get(server: Server, path: str, **params):
    return httpx.get(f"{server.url}{path}", params=params, timeout=30).json()


def submit(server: Server) -> int:
    response = httpx.post(f"{server.url}/experiments", json=FIELDS, timeout=30)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def wait_epochs(server: Server, experiment_id: int, n: int) -> None:
    wait_for(
        lambda: get(server, f"/experiments/{experiment_id}")["epochs_done"] >= n, what=f"{n} epochs"
    )


def wait_finished(server: Server, experiment_id: int, timeout: float = 300) -> dict:
    return wait_for(
        lambda: (
            (e := get(server, f"/experiments/{experiment_id}"))["status"]
            in ("succeeded", "failed", "cancelled")
            and e
        ),
        timeout=timeout,
        what="the experiment to finish",
    )


def query(url: str, sql: str, **params) -> object:
    """One value straight from the database (SQLite or PostgreSQL), not through the API."""
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            return connection.execute(text(sql), params).scalar()
    finally:
        engine.dispose()


def assert_complete_and_equal(
    server: Server, experiment_id: int, reference, url: str | None = None
) -> None:
    rows = get(server, f"/experiments/{experiment_id}/metrics")
    assert [r["epoch"] for r in rows] == list(range(FIELDS["epochs"]))  # each epoch once
    # On a mismatch, the service's log says what happened in between (releases, resumes).
    assert [without_timings(r) for r in rows] == reference, server.log.read_text()[-6000:]
    url = url or f"sqlite:///{server.data_dir / 'metarl.sqlite'}"
    stored = query(url, "SELECT count(*) FROM metrics WHERE experiment_id = :id", id=experiment_id)
    assert stored == FIELDS["epochs"]


def test_kill_9_during_training_then_restart_resumes_with_identical_metrics(
    tmp_path, reference, database_url
):
    env = {**FAST_LEASE, "METARL_DATABASE_URL": database_url}
    first = Server(tmp_path, env).start()
    experiment_id = submit(first)
    wait_epochs(first, experiment_id, 2)
    first.stop(signal.SIGKILL)
    assert query(database_url, "SELECT status FROM experiments") == "running"

    second = Server(tmp_path, env).start()
    try:
        done = wait_finished(second, experiment_id)
        assert done["status"] == "succeeded", done
        assert done["attempts"] == 2
        reasons = [(e["status"], e["reason"]) for e in done["history"]]
        assert any(s == "queued" and "expired" in r for s, r in reasons), reasons
        assert_complete_and_equal(second, experiment_id, reference, database_url)
    finally:
        second.stop()


def test_sigterm_finishes_the_epoch_releases_the_lease_and_resumes(tmp_path, reference):
    first = Server(tmp_path).start()
    experiment_id = submit(first)
    wait_epochs(first, experiment_id, 2)
    assert first.stop(signal.SIGTERM) == 0
    with sqlite3.connect(tmp_path / "metarl.sqlite") as db:
        status, worker, lease = db.execute(
            "SELECT status, worker_id, lease_expires_at FROM experiments"
        ).fetchone()
        assert (status, worker, lease) == ("queued", None, None)
        reason = db.execute("SELECT reason FROM status_events ORDER BY id DESC").fetchone()[0]
        assert "shut down" in reason
        assert (
            db.execute("SELECT count(*) FROM status_events WHERE status = 'failed'").fetchone()[0]
            == 0
        )

    second = Server(tmp_path).start()
    try:
        done = wait_finished(second, experiment_id)
        assert done["status"] == "succeeded"
        assert done["attempts"] == 1  # a graceful release does not use up an attempt
        assert_complete_and_equal(second, experiment_id, reference)
    finally:
        second.stop()


def test_a_frozen_pool_loses_its_experiment_to_another_pool(tmp_path, reference):
    frozen = Server(tmp_path, FAST_LEASE).start()
    experiment_id = submit(frozen)
    wait_epochs(frozen, experiment_id, 1)
    frozen.signal_group(signal.SIGSTOP)  # API, worker and Ray alive, but no heartbeats or writes
    other = Server(tmp_path, FAST_LEASE).start()
    try:
        done = wait_finished(other, experiment_id)
        assert done["status"] == "succeeded"
        owners = [e["worker_id"] for e in done["history"] if e["status"] == "running"]
        assert len(owners) == 2 and owners[0] != owners[1]
        frozen.signal_group(signal.SIGCONT)  # it wakes up and must write nothing more
        time.sleep(5)
        assert_complete_and_equal(other, experiment_id, reference)
        assert get(other, f"/experiments/{experiment_id}")["status"] == "succeeded"
    finally:
        frozen.signal_group(signal.SIGCONT)
        frozen.stop()
        other.stop()


def test_a_backup_taken_mid_training_restores_and_resumes_with_identical_metrics(
    tmp_path, reference
):
    live = Server(tmp_path / "live", FAST_LEASE).start()
    try:
        experiment_id = submit(live)
        wait_epochs(live, experiment_id, 2)
        copy = tmp_path / "copy.sqlite"
        taken = metarl("backup", str(copy), "--data-dir", str(tmp_path / "live"))
        assert taken.returncode == 0, taken.stderr
        again = metarl("backup", str(copy), "--data-dir", str(tmp_path / "live"))
        assert (
            again.returncode == 2 and "exists" in again.stderr and "Traceback" not in again.stderr
        )
    finally:
        live.stop(signal.SIGKILL)
    restored = tmp_path / "restored"
    restored.mkdir()
    copy.rename(restored / "metarl.sqlite")
    with sqlite3.connect(restored / "metarl.sqlite") as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert db.execute("SELECT count(*) FROM metrics").fetchone()[0] >= 2
    second = Server(restored, FAST_LEASE).start()
    try:
        done = wait_finished(second, experiment_id)
        assert done["status"] == "succeeded", done
        assert_complete_and_equal(second, experiment_id, reference)
    finally:
        second.stop()


def test_a_dead_ray_runtime_releases_the_experiment_without_spending_an_attempt(
    tmp_path, reference
):
    # Ray's driver gives its GCS 60 s to come back before it exits; 10 s keeps the test short.
    env = {**FAST_LEASE, "RAY_gcs_rpc_server_reconnect_timeout_s": "10"}
    server = Server(tmp_path, env).start()
    try:
        experiment_id = submit(server)
        wait_epochs(server, experiment_id, 2)
        doomed = server.ray_processes()
        assert len(doomed) >= 3  # gcs, raylet, actors
        for pid in doomed:
            os.kill(pid, signal.SIGKILL)
        done = wait_finished(server, experiment_id)
        assert done["status"] == "succeeded", done
        released = [e for e in done["history"] if e["status"] == "queued"][1:]
        assert released and all("will resume" in e["reason"] for e in released), released
        assert done["attempts"] == 1  # every lost claim was given back
        assert get(server, "/health")["ray"] == "up"
        assert_complete_and_equal(server, experiment_id, reference)
    finally:
        server.stop()
