"""The notebook client against a real service: a sweep submitted from Python, its runs and
metrics as DataFrames equal to what the REST API and its CSV say."""

import io

import pandas as pd
import pytest

from service.client import Client
from tests.conftest import TINY_FIELDS, Server, wait_for

pytestmark = [pytest.mark.subprocess, pytest.mark.ray]


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    server = Server(tmp_path_factory.mktemp("client")).start()
    yield Client(server.url)
    server.stop()


def test_a_sweep_from_a_notebook_and_its_runs_and_metrics_as_dataframes(client):
    ids = client.sweep(tasks=["reach-v3"], algorithms=["maml"], seeds=[0, 1], settings=TINY_FIELDS)
    one = client.submit(task="push-v3", seed=3, **TINY_FIELDS)
    wait_for(lambda: set(client.runs()["status"]) == {"succeeded"}, timeout=300, what="the runs")

    runs = client.runs()
    assert list(runs["id"]) == [*ids, one]  # oldest first
    assert list(runs["task"]) == ["reach-v3", "reach-v3", "push-v3"]
    assert list(runs["seed"]) == [0, 1, 3] and list(runs["epochs"]) == [2, 2, 2]  # spec fields
    assert runs["finished_at"].dt.tz is not None
    assert list(client.runs(task="push-v3")["id"]) == [one]

    metrics = client.metrics(runs["id"])
    assert list(metrics.columns[:3]) == ["experiment_id", "epoch", "env_steps"]
    for experiment_id in ids:
        csv = pd.read_csv(io.StringIO(client.api.metrics_csv(experiment_id)))
        mine = metrics[metrics["experiment_id"] == experiment_id].drop(columns="experiment_id")
        pd.testing.assert_frame_equal(mine.reset_index(drop=True), csv)
    rows = client.api.metrics(one)
    assert list(client.metrics(one)["test_success"]) == [r["test_success"] for r in rows]
