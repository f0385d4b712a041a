"""The notebook client against a real service: a sweep submitted from Python, its runs and
metrics as DataFrames equal to what the REST API and its CSV say."""

import io
import subprocess
import sys

import pandas as pd
import pytest

from core.specs.presets import TINY_FIELDS
from service.client import Client
from tests.conftest import wait_for
from tests.system.conftest import Server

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


def test_the_runs_table_sorts_and_groups_by_results_and_the_cli_prints_it(client):
    """After the first test's runs: each run's final and best meta-test success are those of
    its metric rows; a sort by them is ordered, missing values last; groups keep tasks apart
    and count only runs with a value; `metarl list` prints the same, without torch."""
    from tests.system.conftest import metarl

    api = client.api
    runs = {e["id"]: e for e in api.all_experiments()}
    assert len(runs) == 3
    for experiment_id, run in runs.items():
        rows = api.metrics(experiment_id)
        tests = [r["test_success"] for r in rows if r["test_success"] is not None]
        assert run["best_test_success"] == (max(tests) if tests else None)
        assert run["final_test_success"] == rows[-1]["final_test_success"] is not None
        assert run["wall_seconds"] == pytest.approx(sum(r["epoch_seconds"] for r in rows))

    by_final = api.experiments(sort="final_test_success", order="desc")["items"]
    finals = [e["final_test_success"] for e in by_final]
    assert finals == sorted(finals, reverse=True)
    assert api.experiments(sort="task")["items"][0]["id"] == max(runs)  # push first

    groups = api.groups(group_by=["task", "arm"])
    assert [g["key"] for g in groups] == [
        {"task": "reach-v3", "arm": "maml"},
        {"task": "push-v3", "arm": "maml"},
    ]
    reach = groups[0]
    values = [runs[i]["final_test_success"] for i in reach["ids"]]
    assert reach["final_test_success"]["n"] == 2
    assert reach["final_test_success"]["mean"] == pytest.approx(sum(values) / 2)
    assert groups[1]["final_test_success"]["sd"] is None  # one run: no spread
    assert reach["sweeps"] == [runs[reach["ids"][0]]["sweep_id"]] and groups[1]["sweeps"] == []
    by_spec = api.groups(group_by=["inner_lr"], task="reach-v3")
    assert [len(g["ids"]) for g in by_spec] == [2]
    # A weighting's field by its dotted path; a knob of another kind reads as missing.
    by_kind = api.groups(group_by=["weighting.kind", "weighting.temperature"])
    assert [g["key"] for g in by_kind] == [
        {"weighting.kind": "paper", "weighting.temperature": None}
    ]
    with pytest.raises(Exception, match="neither a field"):
        api.groups(group_by=["no_such_field"])

    probe = (
        "import sys; from service.cli.main import main; rc = main(sys.argv[1:]); "
        "print('loaded:', sorted(m for m in ('torch', 'metaworld', 'ray', 'sqlalchemy') "
        "if m in sys.modules)); sys.exit(rc)"
    )
    listed = subprocess.run(
        [sys.executable, "-c", probe, "list", "--url", api.url, "--sort", "final_test_success"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert listed.returncode == 0, listed.stderr
    assert "loaded: []" in listed.stdout
    header, *lines = listed.stdout.splitlines()
    assert header.split()[:4] == ["id", "status", "task", "arm"]
    assert f"{by_final[-1]['final_test_success']:.3f}" in lines[0]  # ascending: lowest first
    grouped = metarl("list", "--url", api.url, "--group-by", "task", "arm")
    assert grouped.returncode == 0, grouped.stderr
    assert "reach-v3" in grouped.stdout and "(2)" in grouped.stdout
    bad = metarl("list", "--url", api.url, "--sort", "no_such_column")
    assert bad.returncode == 1 and "sort" in bad.stderr
    # `where` terms: the CLI's and the notebook client's are the API's.
    best = max(runs.values(), key=lambda e: e["final_test_success"])
    above = f"final_test_success>={best['final_test_success']}"
    found = metarl("list", "--url", api.url, "--where", above, "--where", "task=" + best["task"])
    assert found.returncode == 0, found.stderr
    rows = found.stdout.splitlines()[1:-1]
    expected = [
        i
        for i, e in sorted(runs.items())
        if e["final_test_success"] >= best["final_test_success"] and e["task"] == best["task"]
    ]
    assert [int(r.split()[0]) for r in rows] == expected
    frame = client.runs(where=["first_order=false", "task=push-v3"])
    assert list(frame["id"]) == [e["id"] for e in runs.values() if e["task"] == "push-v3"]
    refused = metarl("list", "--url", api.url, "--where", "hidden_sizes=[1]")
    assert refused.returncode == 1 and "hidden_sizes holds a list" in refused.stderr
    assert "Traceback" not in refused.stderr


def test_runs_are_named_tagged_and_annotated_from_the_cli_and_found_by_tag(client):
    """After the first test's runs: `metarl label` names and tags one, `metarl list --tag`
    finds it alone, and the notebook's runs carry the labels."""
    from tests.system.conftest import metarl

    url = client.api.url
    first = client.runs()["id"].iloc[0]
    labelled = metarl("label", str(first), "--url", url, "--name", "best", "--tag", "keep")
    assert labelled.returncode == 0, labelled.stderr
    assert "'best'  #keep" in labelled.stdout
    noted = metarl("label", str(first), "--url", url, "--note", "the one to show")
    assert "note: the one to show" in noted.stdout
    listed = metarl("list", "--url", url, "--tag", "keep")
    assert listed.returncode == 0, listed.stderr
    rows = listed.stdout.splitlines()[1:-1]
    assert len(rows) == 1 and rows[0].split()[0] == str(first) and "best #keep" in rows[0]
    runs = client.runs(tag="keep")
    assert list(runs["id"]) == [first] and runs["note"].iloc[0] == "the one to show"
    refused = metarl("label", str(first), "--url", url, "--tag", "no spaces")
    assert refused.returncode == 1 and "tags" in refused.stderr
    nothing = metarl("label", str(first), "--url", url)
    assert nothing.returncode == 2 and "give --name" in nothing.stderr


def test_the_notebook_example_of_the_api_docs_runs_as_written(client):
    """docs/API.md's example, taken from the page and run against this service (after the
    first test's runs): its per-arm table counts the finished reach-v3 runs. What it
    queues is cancelled afterwards (a whole sweep at once)."""
    from tests.conftest import ROOT

    page = (ROOT / "docs" / "API.md").read_text()
    start = page.index("```python\nfrom service.client import Client")
    code = page[start + len("```python\n") : page.index("```", start + 3)]
    code = code.replace('Client("http://127.0.0.1:8000")', f"Client({client.api.url!r})")
    assert code.count(client.api.url) == 1
    names: dict = {}
    exec(compile(code, "docs/API.md", "exec"), names)
    table = names["by_arm"]["final_test_success"].agg(["mean", "std", "count"])
    assert table.loc["maml", "count"] == 2
    client.api.cancel_sweep(client.api.experiment(names["ids"][0])["sweep_id"])
    client.api.cancel(names["one"])
