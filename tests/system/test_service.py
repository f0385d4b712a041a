"""The REST service: a real `metarl serve` process, real HTTP, real SQLite, real Ray."""

import csv
import io
import json
import sqlite3
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from xml.etree import ElementTree

import httpx
import pytest
from PIL import Image

from core.run.metrics import CSV_COLUMNS, csv_value
from core.specs.presets import TINY_FIELDS
from tests.conftest import ROOT, wait_for
from tests.system.conftest import Server, metarl, tiny_flags

pytestmark = [pytest.mark.subprocess, pytest.mark.ray]

TERMINAL = {"succeeded", "failed", "cancelled"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = Server(tmp_path_factory.mktemp("service")).start()
    yield server
    server.stop()


@pytest.fixture
def api(server):
    with httpx.Client(base_url=server.url, timeout=30) as client:
        yield client


def count_rows(server: Server, table: str) -> int:
    with sqlite3.connect(server.data_dir / "metarl.sqlite") as db:
        return db.execute(f"SELECT count(*) FROM {table}").fetchone()[0]


def assert_valid_plots(api: httpx.Client, experiment_id: int) -> None:
    svg = api.get(f"/experiments/{experiment_id}/plot.svg")
    assert svg.status_code == 200 and svg.headers["content-type"] == "image/svg+xml"
    assert ElementTree.fromstring(svg.content).tag.endswith("svg")
    png = api.get(f"/experiments/{experiment_id}/plot.png")
    assert png.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(png.content)).size[0] > 100


def finished(api: httpx.Client, experiment_id: int) -> dict | None:
    body = api.get(f"/experiments/{experiment_id}").json()
    return body if body["status"] in TERMINAL else None


def test_an_experiment_runs_to_success_and_its_csv_equals_its_json(api):
    created = api.post(
        "/experiments",
        json={"task": "reach-v2", "algorithm": "maml-spsa-track", "seed": 4, **TINY_FIELDS},
    )
    assert created.status_code == 201, created.text
    body = created.json()
    assert body["status"] == "queued" and body["spec"]["task"] == "reach-v3"
    assert body["spec"]["inner_lr"] == 0.1 and body["links"]["csv"].endswith("metrics.csv")

    done = wait_for(lambda: finished(api, body["id"]), what="the experiment to finish")
    assert done["status"] == "succeeded", done
    assert done["epochs_done"] == 2 and done["env_steps"] == 2 * 2 * 2 * 30
    assert [e["status"] for e in done["history"]] == ["queued", "running", "succeeded"]
    # The claim records the code that ran it: this checkout's commit and its packages.
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    claim = done["history"][1]["provenance"]
    assert done["claims"] == 1 and claim["commit"] == head.stdout.strip()
    assert isinstance(claim["dirty"], bool) and claim["packages"]["torch"].startswith("2.")
    assert_valid_plots(api, body["id"])

    rows = api.get(f"/experiments/{body['id']}/metrics").json()
    assert [r["epoch"] for r in rows] == [0, 1]
    text = api.get(f"/experiments/{body['id']}/metrics.csv")
    assert text.headers["content-type"].startswith("text/csv")
    parsed = list(csv.DictReader(io.StringIO(text.text)))
    assert tuple(parsed[0]) == CSV_COLUMNS and len(parsed) == 2
    for from_csv, from_json in zip(parsed, rows, strict=True):
        for key in CSV_COLUMNS:
            assert from_csv[key] == str(csv_value(from_json[key])), key
    newer = api.get(f"/experiments/{body['id']}/metrics", params={"after": 0}).json()
    assert [r["epoch"] for r in newer] == [1]
    assert api.get(f"/experiments/{body['id']}/metrics", params={"after": 1}).json() == []


def test_a_sweep_creates_every_combination_and_a_long_csv(api):
    sweep = api.post(
        "/sweeps",
        json={
            "tasks": ["reach-v3", "push-v3"],
            "algorithms": ["maml", "maml-spsa-delta"],
            "seeds": [3],
            # One warm-up epoch, then one whose weights J applies: the report's weights.
            "settings": {**TINY_FIELDS, "eval_every": 0, "weighting": {"warmup_epochs": 1}},
        },
    )
    assert sweep.status_code == 201, sweep.text
    body = sweep.json()
    ids = [e["id"] for e in body["experiments"]]
    combos = [(e["task"], e["algorithm"], e["seed"]) for e in body["experiments"]]
    assert sorted(combos) == sorted(
        (t, a, 3) for t in ("reach-v3", "push-v3") for a in ("maml", "maml-spsa-delta")
    )
    listed = api.get("/experiments", params={"sweep": body["id"], "limit": 3})
    assert listed.json()["total"] == 4 and len(listed.json()["items"]) == 3

    wait_for(
        lambda: all(finished(api, i) for i in ids),
        timeout=600,
        interval=1,
        what="the sweep to finish",
    )
    status = api.get(f"/sweeps/{body['id']}").json()
    assert status["counts"] == {"succeeded": 4}
    rows = list(csv.DictReader(io.StringIO(api.get(f"/sweeps/{body['id']}/metrics.csv").text)))
    assert list(rows[0])[:6] == ["experiment_id", "owner", "task", "algorithm", "seed", "epoch"]
    keys = [(int(r["experiment_id"]), int(r["epoch"])) for r in rows]
    assert sorted(keys) == sorted((i, e) for i in ids for e in (0, 1))
    assert {r["task"] for r in rows} == {"reach-v3", "push-v3"}
    plot = api.get(f"/sweeps/{body['id']}/plot.svg")
    assert ElementTree.fromstring(plot.content).tag.endswith("svg")
    report = api.get(f"/sweeps/{body['id']}/report").json()
    assert report["tasks"] == ["push-v3", "reach-v3"] and report["unfinished"] == []
    assert set(report["table"]["train"]) == {"maml", "maml-spsa-delta"}
    assert "| maml-spsa-delta |" in api.get(f"/sweeps/{body['id']}/report?format=md").text
    page = api.get(f"/sweeps/{body['id']}/report?format=html")
    assert page.headers["content-type"].startswith("text/html")
    # Table I (train, test), one evaluation table per task, the adaptation gain and the SPSA
    # runs' weights; each run's gain and final sigma in the JSON
    assert page.text.count("<table>") == 6 and "<td>maml-spsa-delta</td>" in page.text
    assert len(report["adaptation"]) == len(ids)
    assert all(a["gain"]["success"]["n"] == 1 and a["final_std"] > 0 for a in report["adaptation"])
    assert sorted((w["arm"], w["task"]) for w in report["weights"]) == [
        ("maml-spsa-delta", "push-v3"),
        ("maml-spsa-delta", "reach-v3"),
    ]
    figure = page.text.split("<img src='")[1].split("'")[0]  # the sweep's curves, inline
    assert figure == f"/sweeps/{body['id']}/plot.svg" and api.get(figure).status_code == 200
    assert set(report["evaluation"]["reach-v3"]["final"]) == {"maml", "maml-spsa-delta"}


def test_concurrent_submissions_are_each_stored_once(api, server):
    before = count_rows(server, "experiments")
    spec = {"task": "reach-v3", **TINY_FIELDS, "epochs": 1}

    def submit(i: int) -> int:
        with httpx.Client(base_url=server.url, timeout=60) as client:
            response = client.post("/experiments", json={**spec, "seed": 100 + i})
            assert response.status_code == 201
            return response.json()["id"]

    with ThreadPoolExecutor(16) as pool:
        ids = list(pool.map(submit, range(40)))
    assert len(set(ids)) == 40
    assert count_rows(server, "experiments") == before + 40

    def retried(_: int) -> int:
        with httpx.Client(base_url=server.url, timeout=60) as client:
            response = client.post(
                "/experiments",
                json={**spec, "seed": 999},
                headers={"Idempotency-Key": "same-request"},
            )
            assert response.status_code in (200, 201)
            return response.json()["id"]

    with ThreadPoolExecutor(8) as pool:
        same = set(pool.map(retried, range(16)))
    assert len(same) == 1
    assert count_rows(server, "experiments") == before + 41
    for i in [*ids, *same]:  # leave the queue empty for the tests after this one
        api.post(f"/experiments/{i}/cancel")


def test_cancel_a_queued_and_a_running_experiment(api):
    long = api.post(
        "/experiments", json={"task": "reach-v3", **TINY_FIELDS, "epochs": 200, "eval_every": 0}
    ).json()
    queued = api.post("/experiments", json={"task": "reach-v3", **TINY_FIELDS}).json()

    wait_for(
        lambda: api.get(f"/experiments/{long['id']}").json()["epochs_done"] >= 1,
        what="the long experiment to train",
    )
    assert_valid_plots(api, long["id"])  # running
    assert_valid_plots(api, queued["id"])  # no metrics yet
    cancelled = api.post(f"/experiments/{queued['id']}/cancel")
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"

    at_request = api.post(f"/experiments/{long['id']}/cancel").json()
    assert at_request["cancel_requested"] and at_request["status"] == "running"
    done = wait_for(lambda: finished(api, long["id"]), what="the running experiment to stop")
    assert done["status"] == "cancelled"
    assert at_request["epochs_done"] <= done["epochs_done"] <= at_request["epochs_done"] + 1
    assert len(api.get(f"/experiments/{long['id']}/metrics").json()) == done["epochs_done"]

    never = api.get(f"/experiments/{queued['id']}").json()
    assert never["status"] == "cancelled" and never["started_at"] is None
    assert never["epochs_done"] == 0
    assert api.post(f"/experiments/{queued['id']}/cancel").status_code == 409


def test_the_command_line_client(server, tmp_path):
    url = ["--url", server.url]
    submitted = metarl(
        "submit",
        *tiny_flags(),
        *url,
    )
    assert submitted.returncode == 0, submitted.stderr
    experiment_id = submitted.stdout.split()[1].rstrip(":")
    watched = metarl("status", experiment_id, "--watch", "--interval", "0.5", *url)
    assert watched.returncode == 0 and "succeeded" in watched.stdout.splitlines()[-1]
    log = server.log.read_text()  # the server says when it is ready, when a run starts and ends
    assert "ready: worker pool" in log
    assert f"experiment {experiment_id} starts: reach-v3 maml seed" in log
    assert f"experiment {experiment_id} succeeded: " in log
    out = tmp_path / "results.csv"
    results = metarl("results", experiment_id, "--csv", "--out", str(out), *url)
    assert results.returncode == 0 and len(out.read_text().strip().splitlines()) == 3
    as_json = metarl("results", experiment_id, "--json", *url)
    rows = json.loads(as_json.stdout)
    assert [row["epoch"] for row in rows] == [0, 1]
    table = metarl("results", experiment_id, *url).stdout.splitlines()
    assert table[0].split()[:3] == ["epoch", "env_steps", "train_success_pre"]
    assert [line.split()[0] for line in table[1:3]] == ["0", "1"]
    final = rows[-1]["final_test_success"]
    assert f"{final:.3f}" in table[2] and f"final {final:.3f}" in watched.stdout
    listing = metarl("list", "--status", "succeeded", *url)
    assert any(line.split()[0] == experiment_id for line in listing.stdout.splitlines()[1:-1])

    scores = tmp_path / "scores.json"
    rounds = ["--rounds", "1", "--envs", "5", "--evaluation-episodes", "1"]
    evaluated = metarl("evaluate", experiment_id, *rounds, "--json", str(scores), *url)
    assert evaluated.returncode == 0, evaluated.stderr[-3000:]
    assert "metalearning_evaluation" in evaluated.stdout and "per-goal count" in evaluated.stdout
    result = json.loads(scores.read_text())
    assert result["experiment_id"] == int(experiment_id) and result["epoch"] == 1
    assert result["metaworld"]["rounds"] == 1 and result["per_goal"]["goals"] == 50

    rejected = metarl("submit", "--task", "nope-v3", "--epochs", "0", *url)
    assert rejected.returncode == 1 and "Traceback" not in rejected.stderr
    assert "task: Value error, unknown task" in rejected.stderr and "epochs:" in rejected.stderr
    unreachable = metarl("list", "--url", "http://127.0.0.1:9")
    assert unreachable.returncode == 1 and "cannot reach the service" in unreachable.stderr


@pytest.mark.parametrize(
    "command",
    [
        ["submit", "--help"],
        ["sweep", "--help"],
        ["submit", "--task", "reach-v3", "--epochs", "2", "--url", "http://127.0.0.1:9"],
        [
            "sweep",
            "--tasks",
            "reach-v3",
            "--algorithms",
            "maml",
            "--seeds",
            "0",
            "--url",
            "http://127.0.0.1:9",
        ],
    ],
)
def test_a_rest_command_imports_no_torch_meta_world_or_ray(command):
    """`submit` and `sweep` build their spec flags from service/cli/spec_flags.json, not from
    the spec: the interpreter's import log names none of the three, however the command ends
    (its help, or a service that cannot be reached)."""
    done = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "service.cli", *command],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    imported = {line.rsplit("|", 1)[-1].strip() for line in done.stderr.splitlines() if "|" in line}
    assert imported, done.stderr[-2000:]  # the log was read
    assert not imported & {"torch", "metaworld", "ray", "mujoco"}, command
    assert done.returncode in (0, 1) and "Traceback" not in done.stderr
