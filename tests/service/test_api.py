"""The REST API in process (no workers): idempotency, lookups and refusals, on a real SQLite."""

import json
import sqlite3
import time
from urllib.parse import quote

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.specs.constraints import ML1_TASKS
from core.specs.model import ALGORITHMS, ExperimentSpec
from core.specs.presets import TINY_FIELDS
from service.api.app import create_app
from service.settings import Settings
from tests.conftest import wait_for
from tests.service.conftest import LOOPBACK, SPEC, client_for, epoch_zero


@pytest.fixture
def data_dir(tmp_path):
    return tmp_path


@pytest.fixture
def api(data_dir):
    with client_for(data_dir) as client:
        yield client


def count_rows(data_dir, table: str) -> int:
    with sqlite3.connect(data_dir / "metarl.sqlite") as db:
        return db.execute(f"SELECT count(*) FROM {table}").fetchone()[0]


def test_a_retry_gets_its_experiment_and_a_reused_key_with_another_body_is_refused(
    tmp_path, database_url
):
    with client_for(tmp_path, database_url=database_url) as api:
        idempotent_submissions(api)


def idempotent_submissions(api: TestClient) -> None:
    first = api.post("/experiments", json=SPEC, headers={"Idempotency-Key": "k1"})
    again = api.post("/experiments", json=SPEC, headers={"Idempotency-Key": "k1"})
    assert (first.status_code, again.status_code) == (201, 200)
    assert again.json()["id"] == first.json()["id"]
    other = api.post(
        "/experiments", json={**SPEC, "task": "push-v3"}, headers={"Idempotency-Key": "k1"}
    )
    assert other.status_code == 409
    assert "different request" in other.json()["detail"] and "k1" in other.json()["detail"]
    assert api.get("/experiments").json()["total"] == 1
    # The same spec spelled differently (a -v2 name, a default written out) is the same request.
    same = {**SPEC, "task": "reach-v2", "algorithm": "maml"}
    assert api.post("/experiments", json=same, headers={"Idempotency-Key": "k1"}).status_code == 200


def test_an_expired_key_names_a_new_experiment(tmp_path):
    with client_for(tmp_path, idempotency_key_hours=1e-6) as api:  # 3.6 ms
        first = api.post("/experiments", json=SPEC, headers={"Idempotency-Key": "old"})
        time.sleep(0.05)
        second = api.post(
            "/experiments", json={**SPEC, "seed": 5}, headers={"Idempotency-Key": "old"}
        )
        assert (first.status_code, second.status_code) == (201, 201)
        assert second.json()["id"] != first.json()["id"]
        assert api.get("/experiments").json()["total"] == 2


def test_lookups_links_and_refusals(api):
    created = api.post("/experiments", json=SPEC).json()
    assert created["links"]["plot"] == f"/experiments/{created['id']}/plot.svg"
    assert api.get("/experiments/12345").status_code == 404
    assert api.get("/experiments/12345/metrics").status_code == 404
    assert api.get("/sweeps/77/report").status_code == 404
    assert api.get("/experiments", params={"status": "sleeping"}).status_code == 422
    assert api.get("/experiments", params={"status": "queued"}).json()["total"] == 1
    sweep = api.post(
        "/sweeps",
        json={"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [0], "settings": {}},
    ).json()
    listed = api.get("/sweeps").json()[0]
    assert sweep["links"] == listed["links"] and set(sweep["links"]) >= {"plot", "report"}
    assert api.post(f"/experiments/{created['id']}/retry").status_code == 409  # still queued
    assert api.post(f"/experiments/{created['id']}/cancel").json()["status"] == "cancelled"
    assert api.post(f"/experiments/{created['id']}/cancel").status_code == 409
    retried = api.post(f"/experiments/{created['id']}/retry").json()
    assert retried["status"] == "queued" and retried["attempts"] == 0
    assert retried["history"][-1]["reason"].startswith("retried")


def test_every_link_is_a_route_the_app_serves_with_the_method_it_takes(api):
    from starlette.routing import Match

    experiment = api.post("/experiments", json=SPEC).json()
    body = {"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [1], "settings": {}}
    sweep = api.post("/sweeps", json=body).json()
    links = [*experiment["links"].items(), *sweep["links"].items()]
    assert len(links) == 16
    for rel, link in links:
        path, _, query = link.partition("?")
        method = "POST" if rel in ("cancel", "retry") else "GET"
        scope = {"type": "http", "path": path, "method": method, "query_string": query.encode()}
        matched = [r for r in api.app.routes if r.matches(scope)[0] == Match.FULL]
        assert len(matched) == 1, (rel, link, method)
    page = api.get(experiment["links"]["page"])
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert api.get(sweep["links"]["report"]).headers["content-type"].startswith("text/html")


def test_a_sweep_stores_every_combination_of_tasks_algorithms_and_seeds(api):
    body = {
        "tasks": ["reach-v3", "push-v3"],
        "algorithms": ["maml", "maml-spsa-delta", "maml-spsa-track"],
        "seeds": [0, 1, 5],
        "settings": {"epochs": 3},
    }
    experiments = api.post("/sweeps", json=body).json()["experiments"]
    combos = [(e["task"], e["algorithm"], e["seed"]) for e in experiments]
    assert sorted(combos) == sorted(
        (t, a, s) for t in body["tasks"] for a in body["algorithms"] for s in body["seeds"]
    )
    assert {e["spec"]["epochs"] for e in experiments} == {3}


def test_a_full_queue_is_refused_with_429_and_stores_nothing(tmp_path):
    with client_for(tmp_path, max_queued=1) as api:
        assert api.post("/experiments", json=SPEC).status_code == 201
        refused = api.post("/experiments", json=SPEC)
        assert refused.status_code == 429 and "queue is full" in refused.json()["detail"]
        sweep = {"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [0, 1]}
        assert api.post("/sweeps", json=sweep).status_code == 429
        assert api.get("/experiments").json()["total"] == 1


BAD_BODIES = [
    ({"task": "fly-v3"}, "task", "unknown task"),
    ({"task": "reach-v3", "algorithm": "ppo"}, "algorithm", "Input should be"),
    ({"task": "reach-v3", "epochs": "many"}, "epochs", "should be a number"),
    ({"task": "reach-v3", "epochs": 2.5}, "epochs", "valid integer"),
    ({"task": "reach-v3", "first_order": "true"}, "first_order", "valid boolean"),
    ({"task": "reach-v3", "epochs": -5}, "epochs", "greater than or equal"),
    ({"task": "reach-v3", "epochs": 10**12}, "epochs", "less than or equal"),
    ({"task": "reach-v3", "max_episode_steps": 100000}, "max_episode_steps", "less than"),
    ({"task": "reach-v3", "meta_batch_size": 0}, "meta_batch_size", "greater than"),
    ({"task": "reach-v3", "episodes_per_task": 10**6}, "episodes_per_task", "less than"),
    ({"task": "reach-v3", "warp_drive": True}, "warp_drive", "Extra inputs"),
    ({"algorithm": "maml"}, "task", "Field required"),
    ({"task": "reach-v3", "hidden_sizes": [10**6]}, "hidden_sizes", "less than"),
    (
        {"task": "reach-v3", "algorithm": "maml-spsa-track", "weighting": {"by": "task"}},
        "weighting",
        "needs weighting.by 'slot'",
    ),
    ({"task": "reach-v3", "weighting": {"kind": "softmax"}}, "weighting", "does not match"),
    ({"task": "reach-v3", "weighting": {"signal": "luck"}}, "signal", "Input should be"),
    (
        {"task": "reach-v3", "weighting": {"kind": "tilted", "tilt_clip": -1}},
        "tilt_clip",
        "greater than",
    ),
    ({"task": "reach-v3", "weighting": {"kind": "tilted", "floor": 0.1}}, "floor", "Extra inputs"),
    ({"task": "reach-v3", "final_test_tasks": 51}, "final_test_tasks", "has 50 held-out tasks"),
    (
        {"task": "push-v3", "algorithm": "maml-spsa-delta", "weighting": {"by": "class"}},
        "weighting",
        "task set",
    ),
    ({"task": "reach-v3", "advantage_scaling": "mad"}, "advantage_scaling", "Input should be"),
    ({"task": "reach-v3", "weighting": {"update": "guess"}}, "update", "Input should be"),
    (
        {
            "task": "reach-v3",
            "algorithm": "maml-spsa-track",
            "weighting": {"kind": "tilted", "update": "gradient"},
        },
        "weighting",
        "use maml-spsa-delta",
    ),
    ({"task": "reach-v3", "weighting": {"prior_looks": -1}}, "prior_looks", "greater than"),
    # The flat weighting fields of before 0.4.0 are refused with their new names.
    ({"task": "reach-v3", "weights_by": "task"}, "body", "weights_by is weighting.by"),
]


@pytest.mark.parametrize("body,field,reason", BAD_BODIES)
def test_bad_specs_get_422_with_field_and_reason_and_store_nothing(
    api, data_dir, body, field, reason
):
    before = count_rows(data_dir, "experiments")
    response = api.post("/experiments", json=body)
    assert response.status_code == 422
    errors = response.json()["detail"]
    assert any(field in map(str, e["loc"]) and reason in e["msg"] for e in errors), errors
    assert count_rows(data_dir, "experiments") == before


def test_malformed_and_oversized_bodies_are_rejected(api, data_dir):
    before = count_rows(data_dir, "experiments")
    malformed = api.post(
        "/experiments",
        content=b'{"task": "reach-v3",',
        headers={"content-type": "application/json"},
    )
    assert malformed.status_code == 422 and "JSON" in malformed.text
    huge = api.post(
        "/experiments",
        content=b'{"task": "' + b"x" * 200_000 + b'"}',
        headers={"content-type": "application/json"},
    )
    assert huge.status_code == 413

    def chunks():
        yield b'{"task": "reach-v3", "pad": "'
        for _ in range(100):
            yield b"y" * 1000
        yield b'"}'

    streamed = api.post(
        "/experiments", content=chunks(), headers={"content-type": "application/json"}
    )
    assert streamed.status_code == 413
    assert count_rows(data_dir, "experiments") == before


def test_bad_sweeps_get_422_and_store_nothing(api, data_dir):
    before = (count_rows(data_dir, "experiments"), count_rows(data_dir, "sweeps"))
    cases = [
        ({"tasks": ["reach-v3", "nope-v3"], "algorithms": ["maml"], "seeds": [0]}, "tasks"),
        (
            {
                "tasks": ["reach-v3"],
                "algorithms": ["maml"],
                "seeds": [0],
                "settings": {"epochs": 0},
            },
            "epochs",
        ),
        (
            {"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [0], "settings": {"seed": 3}},
            "seed",
        ),
        (
            {"tasks": list(ML1_TASKS), "algorithms": list(ALGORITHMS), "seeds": [0, 1, 2, 3]},
            "tasks",
        ),  # 600 experiments, over the limit of 500
        ({"tasks": [], "algorithms": ["maml"], "seeds": [0]}, "tasks"),
        ({"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [1, 1]}, "seeds"),
    ]
    for body, field in cases:
        response = api.post("/sweeps", json=body)
        assert response.status_code == 422, (body, response.text)
        assert any(field in map(str, e["loc"]) for e in response.json()["detail"]), response.text
    assert (count_rows(data_dir, "experiments"), count_rows(data_dir, "sweeps")) == before


def test_unknown_ids_are_404(api):
    for path in (
        "/experiments/999999",
        "/experiments/999999/metrics",
        "/experiments/999999/metrics.csv",
        "/sweeps/999999",
        "/sweeps/999999/metrics.csv",
    ):
        assert api.get(path).status_code == 404, path
    assert api.post("/experiments/999999/cancel").status_code == 404
    assert api.get("/experiments/abc").status_code == 422


@pytest.fixture(scope="module")
def api_only(tmp_path_factory):
    """The API with a token; server errors come back as 500s instead of being raised."""
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("api"), run_workers=False, api_token="s3cret"
    )
    with TestClient(create_app(settings), LOOPBACK, raise_server_exceptions=False) as client:
        yield client


def test_with_a_token_writes_need_it_and_reads_do_not(api_only):
    body = {"task": "reach-v3", "epochs": 1}
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic s3cret"}):
        assert api_only.post("/experiments", json=body, headers=headers).status_code == 401
        assert (
            api_only.post(
                "/sweeps",
                headers=headers,
                json={"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [0]},
            ).status_code
            == 401
        )
    assert api_only.get("/experiments").json()["total"] == 0
    created = api_only.post("/experiments", json=body, headers=AUTH)
    assert created.status_code == 201
    experiment_id = created.json()["id"]
    assert api_only.post(f"/experiments/{experiment_id}/cancel").status_code == 401
    assert api_only.get(f"/experiments/{experiment_id}").json()["status"] == "queued"
    assert api_only.get(f"/experiments/{experiment_id}/metrics.csv").status_code == 200
    assert api_only.get("/health").status_code == 200


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=False)
    | st.text(max_size=30),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=10), children, max_size=4)
    ),
    max_leaves=8,
)
spec_keys = st.sampled_from([*ExperimentSpec.model_fields, "bogus", ""])
bodies = st.dictionaries(spec_keys, json_values, max_size=8) | json_values
AUTH = {"Authorization": "Bearer s3cret"}


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(body=bodies, key=st.one_of(st.none(), st.text(max_size=250)))
def test_fuzzed_experiment_bodies_never_give_a_server_error(api_only, body, key):
    headers = dict(AUTH)
    if key is not None and key.isprintable() and key.isascii() and key.strip() == key and key:
        headers["Idempotency-Key"] = key
    # json.dumps, unlike the client's json=, writes Infinity: the server must cope with it too.
    response = api_only.post(
        "/experiments",
        content=json.dumps(body),
        headers={**headers, "content-type": "application/json"},
    )
    assert response.status_code in (200, 201, 409, 413, 422, 429), (body, response.text)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    body=st.dictionaries(
        st.sampled_from(["tasks", "algorithms", "seeds", "settings", "x"]), json_values, max_size=5
    ),
    path=st.sampled_from(
        [
            "/experiments/{}",
            "/experiments/{}/metrics",
            "/experiments/{}/metrics.csv",
            "/sweeps/{}",
            "/sweeps/{}/metrics.csv",
        ]
    ),
    ident=st.one_of(st.integers(min_value=-(2**70), max_value=2**70), st.text(max_size=12)),
    query=st.dictionaries(
        st.sampled_from(["after", "status", "limit", "offset", "sweep", "task"]),
        st.one_of(st.integers(-(2**70), 2**70), st.text(max_size=12)),
        max_size=3,
    ),
)
def test_fuzzed_sweeps_paths_and_queries_never_give_a_server_error(
    api_only, body, path, ident, query
):
    sweep = api_only.post(
        "/sweeps", content=json.dumps(body), headers={**AUTH, "content-type": "application/json"}
    )
    assert sweep.status_code in (201, 422, 429), (body, sweep.text)
    target = path.format(quote(str(ident), safe=""))
    for response in (
        api_only.get(target, params=query),
        api_only.get("/experiments", params=query),
    ):
        assert response.status_code < 500, (target, query, response.text)


def load_policy(path):
    """docs/API.md's loader, verbatim: plain torch, nothing of this project."""
    import torch

    blob = torch.load(path, weights_only=True)
    weights, arch = blob["state_dict"], blob["policy"]

    def act(obs: torch.Tensor) -> torch.Tensor:  # [N, 39] -> the mean action [N, 4]
        x, layers = obs, len(arch["hidden_sizes"]) + 1
        for i in range(layers):
            x = x @ weights[f"w{i}"].T + weights[f"b{i}"]
            x = torch.tanh(x) if i < layers - 1 or arch["output_tanh"] else x
        return x  # actions ~ N(act(obs), exp(weights["log_std"])^2), clipped to [-1, 1]

    return act, blob


def test_the_trained_policy_downloads_and_acts_like_the_services(api, data_dir, tmp_path):
    import torch

    from core.algo.policy import action_mean
    from core.run.learner import MetaLearner
    from service.storage import queue, results
    from service.storage.db import make_engine, make_sessionmaker

    created = api.post("/experiments", json={**SPEC, "hidden_sizes": [8, 8]}).json()
    assert api.get(created["links"]["policy"]).status_code == 404  # no checkpoint yet
    spec = ExperimentSpec(**{**SPEC, "hidden_sizes": [8, 8]})
    learner = MetaLearner(spec)
    learner.theta = {k: v + 0.1 * torch.randn_like(v) for k, v in learner.theta.items()}
    sessions = make_sessionmaker(make_engine(f"sqlite:///{data_dir / 'metarl.sqlite'}"))
    with sessions() as session:
        assert queue.claim_next(session, "w", 60).id == created["id"]
        results.record_epoch(session, created["id"], "w", epoch_zero(), 60, learner.state_dict())

    response = api.get(created["links"]["policy"])
    assert response.status_code == 200
    path = tmp_path / "policy.pt"
    path.write_bytes(response.content)
    act, blob = load_policy(path)
    assert blob["epoch"] == 0 and blob["spec"]["hidden_sizes"] == [8, 8]
    obs = torch.randn(5, 39)
    assert torch.equal(act(obs), action_mean(spec.policy_config(), learner.theta, obs))
    assert api.get(created["links"]["policy"], params={"epoch": 3}).status_code == 404


def test_the_policy_of_every_meta_tested_epoch_is_kept(api, data_dir, tmp_path):
    """epochs 0-3, meta-tested after 0 and 2: ?epoch= serves those and the latest (3)."""
    import dataclasses

    import torch

    from core.run.learner import MetaLearner
    from service.storage import queue, results
    from service.storage.db import make_engine, make_sessionmaker

    created = api.post("/experiments", json=SPEC).json()
    learner = MetaLearner(ExperimentSpec(**SPEC))
    sessions = make_sessionmaker(make_engine(f"sqlite:///{data_dir / 'metarl.sqlite'}"))
    thetas = []
    with sessions() as session:
        assert queue.claim_next(session, "w", 60).id == created["id"]
        for epoch in range(4):
            learner.theta = {k: v + 0.1 for k, v in learner.theta.items()}
            thetas.append({k: v.clone() for k, v in learner.theta.items()})
            tested = 0.5 if epoch in (0, 2) else None
            row = dataclasses.replace(
                epoch_zero(), epoch=epoch, test_success=tested, final_test_success=None
            )
            results.record_epoch(session, created["id"], "w", row, 60, learner.state_dict())

    def theta_served(epoch: int | None) -> dict:
        response = api.get(
            created["links"]["policy"], params={} if epoch is None else {"epoch": epoch}
        )
        assert response.status_code == 200, response.text
        path = tmp_path / f"policy-{epoch}.pt"
        path.write_bytes(response.content)
        blob = torch.load(path, weights_only=True)
        return blob["epoch"], blob["state_dict"]

    for asked, kept in ((0, 0), (2, 2), (3, 3), (None, 3)):
        epoch, weights = theta_served(asked)
        assert epoch == kept
        assert all(torch.equal(weights[k], thetas[kept][k]) for k in weights)
    missing = api.get(created["links"]["policy"], params={"epoch": 1})
    assert missing.status_code == 404 and "kept: 0, 2, 3" in missing.json()["detail"]


def test_unchanged_resources_answer_304_to_their_etag(api, data_dir):
    from service.storage import queue, results
    from service.storage.db import make_engine, make_sessionmaker

    created = api.post("/experiments", json=SPEC).json()
    paths = [created["links"]["self"], created["links"]["metrics"], created["links"]["csv"]]
    tags = {}
    for path in paths:
        first = api.get(path)
        tags[path] = first.headers["etag"]
        again = api.get(path, headers={"If-None-Match": tags[path]})
        assert again.status_code == 304 and again.content == b""
    assert len(set(tags.values())) == 3  # each resource has its own tag
    sessions = make_sessionmaker(make_engine(f"sqlite:///{data_dir / 'metarl.sqlite'}"))
    with sessions() as session:  # a new epoch arrives: every tag changes
        queue.claim_next(session, "w", 60)
        results.record_epoch(session, created["id"], "w", epoch_zero(), 60, None)
    for path in paths:
        fresh = api.get(path, headers={"If-None-Match": tags[path]})
        assert fresh.status_code == 200 and fresh.headers["etag"] != tags[path]
    assert len(api.get(created["links"]["metrics"]).json()) == 1


def test_list_endpoints_make_the_same_number_of_queries_for_5_or_40_rows(tmp_path):
    from sqlalchemy import event

    def queries(n: int) -> dict[str, int]:
        app = create_app(Settings(data_dir=tmp_path / str(n), run_workers=False))
        with TestClient(app, base_url=LOOPBACK) as client:
            body = {"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": list(range(n))}
            assert client.post("/sweeps", json=body).status_code == 201
            seen: list[str] = []
            event.listen(
                app.state.sessions.kw["bind"], "before_cursor_execute", lambda *a: seen.append(a[2])
            )
            counts = {}
            for path in ("/experiments?limit=100", "/sweeps", "/sweeps/1"):
                seen.clear()
                assert client.get(path).status_code == 200
                counts[path] = len(seen)
        return counts

    assert queries(5) == queries(40)


def claim_order(database_url: str) -> list[int]:
    """What a worker pool would run, in order: the real claim, until the queue is empty."""
    from service.storage import queue
    from service.storage.db import make_engine, make_sessionmaker

    sessions = make_sessionmaker(make_engine(database_url))
    order = []
    with sessions() as session:
        while (claimed := queue.claim_next(session, "test-worker", 60)) is not None:
            order.append(claimed.id)
    return order


def test_the_queue_runs_higher_priority_first_then_in_submission_order(tmp_path, database_url):
    with client_for(tmp_path, database_url=database_url) as api:
        queue_with_priorities(api, database_url)


def queue_with_priorities(api: TestClient, database_url: str) -> None:
    ids = [api.post("/experiments", json={**SPEC, "seed": s}).json()["id"] for s in range(3)]
    urgent = api.post("/experiments", json={**SPEC, "seed": 3}, params={"priority": 5}).json()
    assert urgent["priority"] == 5
    sweep = api.post(
        "/sweeps",
        json={"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [4], "priority": -1},
    ).json()
    (late,) = (e["id"] for e in sweep["experiments"])
    moved = api.patch(f"/experiments/{ids[2]}", json={"priority": 5})
    assert moved.status_code == 200 and moved.json()["priority"] == 5
    assert "priority set to 5" in moved.json()["history"][-1]["reason"]

    for bad in ({"priority": "high"}, {"priority": 1.5}, {"priority": 10**6}, {"status": "x"}, {}):
        refused = api.patch(f"/experiments/{ids[0]}", json=bad)
        assert refused.status_code == 422, bad
    assert api.post("/experiments", json=SPEC, params={"priority": 1001}).status_code == 422
    assert api.patch("/experiments/999", json={"priority": 1}).status_code == 404

    assert claim_order(database_url) == [ids[2], urgent["id"], ids[0], ids[1], late]


def test_a_report_of_any_experiments_and_its_refusals(api):
    ids = [api.post("/experiments", json={**SPEC, "seed": s}).json()["id"] for s in (0, 1)]
    report = api.get(f"/reports?ids={ids[0]},{ids[1]}")
    assert report.status_code == 200 and report.json()["arms"] == ["maml"]
    assert report.json()["unfinished"] == ids  # queued runs are listed, not averaged in
    assert "Table I" in api.get(f"/reports?ids={ids[0]}&format=md").text
    # A browser asks for a page (Accept: text/html first) and gets one; format= still wins.
    browser = {"Accept": "text/html,application/xhtml+xml,*/*;q=0.8"}
    page = api.get(f"/reports?ids={ids[0]}", headers=browser)
    assert page.headers["content-type"].startswith("text/html") and "Table I" in page.text
    # The page leads back: to the dashboard, to the comparison of its runs, to each run.
    both = api.get(f"/reports?ids={ids[0]},{ids[1]}&format=html").text
    for href in ("/", f"/ui/compare?ids={ids[0]},{ids[1]}", *(f"/ui/experiments/{i}" for i in ids)):
        assert f"href='{href}'" in both, href
    assert api.get(f"/reports?ids={ids[0]}&format=json", headers=browser).json()["arms"]
    missing = api.get(f"/reports?ids={ids[0]},999999")
    assert missing.status_code == 404 and "999999" in missing.json()["detail"]
    assert api.get("/reports?ids=1,x").status_code == 422
    assert api.get("/reports?ids=" + ",".join(map(str, range(1, 202)))).status_code == 422
    listed = api.get("/experiments").json()["items"]
    assert {e["arm"] for e in listed} == {"maml"}


def test_a_video_needs_a_kept_policy_then_renders_once_and_is_cached(api, data_dir):
    from core.run.learner import MetaLearner
    from service.storage import queue, results
    from service.storage.db import make_engine, make_sessionmaker

    created = api.post("/experiments", json=SPEC).json()
    refused = api.get(created["links"]["video"])
    assert refused.status_code == 404 and "no checkpoint yet" in refused.json()["detail"]
    sessions = make_sessionmaker(make_engine(f"sqlite:///{data_dir / 'metarl.sqlite'}"))
    with sessions() as session:
        assert queue.claim_next(session, "w", 60).id == created["id"]
        learner = MetaLearner(ExperimentSpec(**SPEC))
        results.record_epoch(session, created["id"], "w", epoch_zero(), 60, learner.state_dict())
    # reach-v3 has 50 held-out goals: 50 names none of them; 250 is no goal of any task.
    no_goal = api.get(created["links"]["video"], params={"goal": 50})
    assert no_goal.status_code == 404 and "0-49" in no_goal.json()["detail"]
    assert api.get(created["links"]["video"], params={"goal": 250}).status_code == 422
    assert api.get(created["links"]["video"], params={"epoch": 7}).status_code == 404
    first = api.get(created["links"]["video"], params={"goal": 2})
    assert first.status_code == 202 and first.headers["retry-after"] == "2"  # rendering
    video = wait_for(
        lambda: (
            (v := api.get(created["links"]["video"], params={"goal": 2})).status_code == 200 and v
        ),
        timeout=300,
        what="the video",
    )
    assert video.headers["content-type"] == "image/gif"
    cached = data_dir / "videos" / f"experiment-{created['id']}-epoch-0-goal-2.gif"
    assert cached.read_bytes() == video.content  # rendered once, served from disk after
    assert api.get(created["links"]["video"], params={"goal": 2}).content == video.content


def test_experiments_and_sweeps_carry_a_name_tags_and_a_note_settable_at_submit_and_after(api):
    made = api.post(
        "/experiments",
        json=SPEC,
        params={"name": "baseline", "tag": ["reach", "paper:table-1"], "note": "first try"},
    ).json()
    assert (made["name"], made["tags"], made["note"]) == (
        "baseline",
        ["reach", "paper:table-1"],
        "first try",
    )
    other = api.post("/experiments", json={**SPEC, "seed": 1}).json()
    assert (other["name"], other["tags"], other["note"]) == (None, [], None)

    # A field left out stays; "" clears; the priority is untouched by a relabel.
    changed = api.patch(f"/experiments/{made['id']}", json={"tags": ["reach", "keep"]}).json()
    assert (changed["name"], changed["tags"], changed["priority"]) == (
        "baseline",
        ["reach", "keep"],
        0,
    )
    cleared = api.patch(f"/experiments/{made['id']}", json={"note": ""}).json()
    assert cleared["note"] is None and cleared["tags"] == ["reach", "keep"]
    for bad in ({"tags": ["a b"]}, {"tags": ["x" * 65]}, {"name": "n" * 201}, {"colour": 1}):
        refused = api.patch(f"/experiments/{made['id']}", json=bad)
        assert refused.status_code == 422, bad
    assert api.post("/experiments", json=SPEC, params={"tag": "a,b"}).status_code == 422
    assert api.get(f"/experiments/{made['id']}").json()["tags"] == ["reach", "keep"]

    # The tag filter matches whole tags: "kee" and "%" find nothing.
    assert [e["id"] for e in api.get("/experiments", params={"tag": "keep"}).json()["items"]] == [
        made["id"]
    ]
    for partial in ("kee", "%", "_eep"):
        assert api.get("/experiments", params={"tag": partial}).json()["total"] == 0

    sweep = api.post(
        "/sweeps",
        json={
            "tasks": ["reach-v3"],
            "algorithms": ["maml"],
            "seeds": [0],
            "settings": TINY_FIELDS,
            "name": "grid",
            "tags": ["g1"],
        },
    ).json()
    assert (sweep["name"], sweep["tags"], sweep["note"]) == ("grid", ["g1"], None)
    assert "name" not in sweep["request"] and "tags" not in sweep["request"]
    relabelled = api.patch(f"/sweeps/{sweep['id']}", json={"note": "the grid of Table I"})
    assert relabelled.status_code == 200 and relabelled.json()["note"] == "the grid of Table I"
    listed = {s["id"]: s for s in api.get("/sweeps").json()}
    assert listed[sweep["id"]]["name"] == "grid" and listed[sweep["id"]]["tags"] == ["g1"]


def test_experiments_are_filtered_by_any_spec_field_and_any_result(tmp_path, database_url):
    """`where` terms on spec fields (a weighting's nested one too) and on the runs table's
    results, on SQLite and PostgreSQL, the same in /experiments and /experiment-groups; an
    unknown field, a list, a word for a number, an order on text: 422s naming them."""
    import dataclasses

    from service.storage import queue, results
    from service.storage.db import make_engine, make_sessionmaker

    specs = [
        {**SPEC, "inner_lr": 0.05},
        {**SPEC, "inner_lr": 0.1, "seed": 1},
        {**SPEC, "algorithm": "maml-spsa-delta", "weighting": {"kind": "tilted"}},
    ]
    with client_for(tmp_path, database_url=database_url) as api:
        ids = [api.post("/experiments", json=spec).json()["id"] for spec in specs]
        sessions = make_sessionmaker(make_engine(database_url))
        with sessions() as session:  # the first two finish with final success 0.2 and 0.7
            for final in (0.2, 0.7):
                claimed = queue.claim_next(session, "w", 60)
                row = dataclasses.replace(epoch_zero(), final_test_success=final)
                results.record_epoch(session, claimed.id, "w", row, 60, None)

        def matching(*terms: str) -> list[int]:
            page = api.get("/experiments", params={"where": list(terms)})
            assert page.status_code == 200, page.text
            groups = api.get(
                "/experiment-groups", params={"where": list(terms), "group_by": "seed"}
            ).json()
            grouped = sorted(i for g in groups for i in g["ids"])
            found = [e["id"] for e in page.json()["items"]]
            assert page.json()["total"] == len(found) and grouped == found
            return found

        assert matching("inner_lr=0.05") == [ids[0]]
        assert matching("inner_lr >= 0.05") == ids
        assert matching("inner_lr<0.1", "seed=0") == [ids[0]]
        assert matching("weighting.kind=tilted") == [ids[2]]
        assert matching("algorithm!=maml") == [ids[2]]
        assert matching("final_test_success>0.5") == [ids[1]]
        assert matching("final_test_success<=0.7", "task=reach-v3") == ids[:2]
        assert matching("first_order=false") == ids
        assert matching("epochs_done=0") == [ids[2]]
        refused = {
            "no_such_field=1": "'no_such_field' is neither a spec field nor a result",
            "hidden_sizes=[64]": "hidden_sizes holds a list or an object",
            "inner_lr=fast": "inner_lr is a number",
            "task>reach": "task is not a number",
            "first_order=yes": "first_order is true or false",
            "inner_lr": "is not FIELD OP VALUE",
            "final_test_success=nan": "final_test_success is a number",
        }
        for term, message in refused.items():
            for path in ("/experiments", "/experiment-groups?group_by=seed"):
                response = api.get(path, params={"where": term})
                assert response.status_code == 422, (term, response.text)
                (error,) = response.json()["detail"]
                assert error["loc"] == ["query", "where"] and message in error["msg"], error


def test_a_spec_is_stored_with_its_version_and_shown_in_todays_shape(tmp_path):
    from core.specs.upgrade import SPEC_VERSION, VERSION_KEY

    with client_for(tmp_path) as api:
        created = api.post("/experiments", json=SPEC).json()
    assert VERSION_KEY not in created["spec"]  # the storage's stamp, not a spec field
    with sqlite3.connect(tmp_path / "metarl.sqlite") as db:
        stored = json.loads(db.execute("SELECT spec FROM experiments").fetchone()[0])
        assert stored[VERSION_KEY] == SPEC_VERSION
        # The same experiment as 0.3.0 stored it: no stamp, the weighting's flat fields.
        old = {k: v for k, v in stored.items() if k not in (VERSION_KEY, "weighting")}
        old |= {"weighting": "tilted", "tilt_temperature": 0.5}
        db.execute("UPDATE experiments SET spec = ?", (json.dumps(old),))
    with client_for(tmp_path) as api:
        shown = api.get(f"/experiments/{created['id']}").json()["spec"]
    assert shown["weighting"]["kind"] == "tilted" and shown["weighting"]["temperature"] == 0.5
    assert "tilt_temperature" not in shown and VERSION_KEY not in shown
