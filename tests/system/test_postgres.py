"""The service on a real PostgreSQL: an API process and two worker processes on one database.

(Migrations, the API and the queue order run on both databases through the `database_url`
fixture in their own test modules.)
"""

import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from sqlalchemy import create_engine, text

from core.specs.presets import TINY_FIELDS
from service.cli.local import kill_tree
from tests.conftest import ROOT, wait_for
from tests.service.postgres import new_database
from tests.system.conftest import FAST, Server

pytestmark = [pytest.mark.subprocess, pytest.mark.ray]

FIELDS = {**TINY_FIELDS, "task": "reach-v3", "epochs": 4, "max_episode_steps": 40}
# A lease short enough for the test, long enough for a busy machine's epoch.
LEASE = {"METARL_LEASE_SECONDS": "8", "METARL_HEARTBEAT_SECONDS": "1"}


class WorkerProcess:
    """`metarl worker` as its own process group, with its own 1-CPU local Ray."""

    def __init__(self, data_dir: Path, url: str, name: str) -> None:
        env = {**os.environ, **FAST, **LEASE, "DATABASE_URL": url, "METARL_RAY_NUM_CPUS": "1"}
        env.update(PYTHONPATH=str(ROOT), METARL_DATA_DIR=str(data_dir))
        self.log = data_dir / f"{name}.log"
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "worker", "--worker-id", name],
            cwd=ROOT,
            env=env,
            stdout=self.log.open("a"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def kill(self) -> None:
        """kill -9 of the worker and everything it started (its Ray)."""
        kill_tree(self.process)


def claims(url: str) -> dict[int, list[str]]:
    """experiment id -> the worker ids that claimed it, in order."""
    with create_engine(url).connect() as connection:
        rows = connection.execute(
            text("SELECT experiment_id, worker_id FROM status_events WHERE reason = 'claimed'")
        ).all()
    out: dict[int, list[str]] = {}
    for experiment_id, worker_id in rows:
        out.setdefault(experiment_id, []).append(worker_id)
    return out


def test_two_workers_share_one_postgres_and_survive_a_kill_9(tmp_path, postgres_server):
    url = new_database(postgres_server)
    api = Server(tmp_path, {"DATABASE_URL": url, **LEASE}, serve_args=("--no-workers",)).start()
    workers = [WorkerProcess(tmp_path, url, f"worker-{i}") for i in range(2)]
    try:
        ids = []
        for seed in range(4):
            response = httpx.post(f"{api.url}/experiments", json={**FIELDS, "seed": seed})
            assert response.status_code == 201, response.text
            ids.append(response.json()["id"])

        def experiment(i: int) -> dict:
            return httpx.get(f"{api.url}/experiments/{i}", timeout=30).json()

        # kill -9 the first worker that is in the middle of an experiment
        victim, running = wait_for(
            lambda: next(
                (
                    (w, e["id"])
                    for e in map(experiment, ids)
                    for w in workers
                    if e["status"] == "running"
                    and e["epochs_done"] >= 1
                    and e["history"][-1]["worker_id"] == w.process.args[-1]
                ),
                None,
            ),
            timeout=300,
            what="a worker in the middle of an experiment",
        )
        victim.kill()

        done = [
            wait_for(
                lambda i=i: (e := experiment(i))["status"] in ("succeeded", "failed") and e,
                timeout=600,
                what=f"experiment {i} to finish",
            )
            for i in ids
        ]
        assert [e["status"] for e in done] == ["succeeded"] * 4, [e["error"] for e in done]
        for e in done:  # every epoch once
            rows = httpx.get(f"{api.url}/experiments/{e['id']}/metrics", timeout=30).json()
            assert [r["epoch"] for r in rows] == list(range(FIELDS["epochs"]))
        by_experiment = claims(url)
        survivor = next(w for w in workers if w is not victim).process.args[-1]
        # Never two workers on one experiment at a time: only the killed one's was claimed
        # twice, by the survivor once its lease ran out.
        assert by_experiment[running][-1] == survivor and len(by_experiment[running]) == 2
        assert all(len(c) == 1 for i, c in by_experiment.items() if i != running), by_experiment
        assert experiment(running)["attempts"] == 2
    finally:
        for w in workers:
            w.kill()
        api.stop()
