"""Upgrading a database written by the previous release keeps every row and resumes its runs.

`fixtures/release-0.1.0.sqlite` was written by release 0.1.0 (commit 5eebf99, schema 0001):
a 3-algorithm x 2-seed sweep and three more experiments (succeeded, cancelled, one killed
with kill -9 while running, with its checkpoint after epoch 3). Every new migration must
pass this test on a copy of it.
"""

import json
import shutil
import signal
import sqlite3
from pathlib import Path

import httpx
import pytest

from service.storage.checkpoints import decode_state
from service.storage.db import upgrade_to_head
from tests.conftest import wait_for
from tests.system.conftest import Server

pytestmark = [pytest.mark.subprocess, pytest.mark.ray]

FIXTURE = Path(__file__).parents[1] / "fixtures" / "release-0.1.0.sqlite"
TABLES = ("experiments", "sweeps", "status_events", "metrics", "checkpoints")
OLD_METRIC_COLUMNS = (
    "experiment_id, epoch, env_steps, train_success_pre, train_success_post, train_return_pre,"
    " train_return_post, test_success, test_return, mean_kl, ls_step, meta_loss, spsa_weights,"
    " sample_seconds, learn_seconds, test_seconds, epoch_seconds"
)


def snapshot(path: Path) -> dict:
    with sqlite3.connect(path) as db:
        return {
            "counts": {t: db.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in TABLES},
            "metrics": db.execute(
                f"SELECT {OLD_METRIC_COLUMNS} FROM metrics ORDER BY experiment_id, epoch"
            ).fetchall(),
            "checkpoints": db.execute(
                "SELECT experiment_id, epoch, state FROM checkpoints ORDER BY experiment_id"
            ).fetchall(),
        }


def test_the_previous_release_database_upgrades_without_losing_a_row_and_resumes(tmp_path):
    shutil.copy(FIXTURE, tmp_path / "metarl.sqlite")
    before = snapshot(tmp_path / "metarl.sqlite")
    assert before["counts"]["metrics"] > 0 and before["counts"]["checkpoints"] > 0
    upgrade_to_head(f"sqlite:///{tmp_path / 'metarl.sqlite'}")
    after = snapshot(tmp_path / "metarl.sqlite")
    assert after["counts"] == before["counts"]
    assert after["checkpoints"] == before["checkpoints"]
    for old, new in zip(before["metrics"], after["metrics"], strict=True):
        assert old[:12] == new[:12] and old[13:] == new[13:]
        weights = None if old[12] is None else [float(w) for w in old[12].split(";")]
        assert (None if new[12] is None else json.loads(new[12])) == weights
    for _, _, blob in after["checkpoints"]:
        assert set(decode_state(blob)["theta"]) >= {"w0", "b0", "log_std"}

    with sqlite3.connect(tmp_path / "metarl.sqlite") as db:
        # every stored experiment keeps its place in the queue
        assert db.execute("SELECT DISTINCT priority FROM experiments").fetchall() == [(0,)]
        # what predates users belongs to "legacy": only an admin may change it
        for table in ("experiments", "sweeps"):
            assert db.execute(f"SELECT DISTINCT owner FROM {table}").fetchall() == [("legacy",)]
        (killed,) = db.execute("SELECT id FROM experiments WHERE status = 'running'").fetchone()
        (checkpoint,) = db.execute(
            "SELECT epoch FROM checkpoints WHERE experiment_id = ?", (killed,)
        ).fetchone()
    server = Server(tmp_path, {"METARL_LEASE_SECONDS": "3"}).start()
    try:
        url = f"{server.url}/experiments/{killed}"
        wait_for(
            lambda: httpx.get(url, timeout=30).json()["epochs_done"] >= checkpoint + 3,
            what="the killed experiment to resume",
        )
        httpx.post(f"{url}/cancel", timeout=30)
        rows = httpx.get(f"{url}/metrics", timeout=30).json()
        epochs = [r["epoch"] for r in rows]
        assert epochs == list(range(len(epochs)))  # each epoch once, none lost
        assert rows[-1]["train_tasks"] is not None and rows[0]["train_tasks"] is None
        reasons = [h["reason"] for h in httpx.get(url, timeout=30).json()["history"]]
        assert any("will resume" in r for r in reasons), reasons
    finally:
        server.stop(signal.SIGTERM)
