"""Sequential sweeps: the design's error rates under optional stopping (by simulation), its
decisions on known differences, and a sweep that stops itself on a real database."""

import dataclasses
import math

import numpy as np
import pytest

from core.analysis.sequential import Design, StoppingRule, Verdict, decide, simulate
from core.specs.presets import TINY_FIELDS
from tests.service.conftest import client_for, epoch_zero

ARMS = ["maml-spsa-delta", "maml"]


def sweep_body(seeds: int = 6, **rule) -> dict:
    return {
        "tasks": ["reach-v3"],
        "algorithms": ["maml", "maml-spsa-delta"],
        "seeds": list(range(seeds)),
        "settings": TINY_FIELDS,
        "stopping_rule": {"arms": ARMS, "margin": 0.05, **rule},
    }


@pytest.mark.parametrize("spending", ["obrien-fleming", "pocock"])
@pytest.mark.parametrize("shape", ["normal", "t3"])
def test_the_chance_of_a_false_difference_is_at_most_alpha_whatever_the_looks(spending, shape):
    """10,000 studies of 12 pairs with no true difference, looking after every pair: the
    share that declares a difference is alpha plus at most 3 Monte Carlo standard errors
    (a naive t test at every look declares one about 3 times as often)."""
    design = Design.planned(0.05, 0.05, max_pairs=12, look_every=1, spending=spending)
    rng = np.random.default_rng(7)
    studies = 10_000
    d = (
        rng.standard_normal((studies, 12))
        if shape == "normal"
        else rng.standard_t(3, (studies, 12))
    )
    verdict, _ = simulate(design, 0.1 * d)
    false_difference = np.mean(verdict == 1)
    assert false_difference <= 0.05 + 3 * math.sqrt(0.05 * 0.95 / studies)
    naive = dataclasses.replace(design, bounds=tuple(2.2 for _ in design.looks))
    assert np.mean(simulate(naive, 0.1 * d)[0] == 1) > 2 * 0.05


def test_equivalence_is_declared_at_most_alpha_over_2_of_the_time_at_the_margin():
    design = Design.planned(0.05, 0.05, max_pairs=20, look_every=2, spending="pocock")
    d = np.random.default_rng(8).normal(0.05, 0.05, (10_000, 20))
    verdict, _ = simulate(design, d)
    assert np.mean(verdict == 2) <= 0.025 + 3 * math.sqrt(0.025 * 0.975 / 10_000)


def test_decide_stops_at_the_first_look_that_answers():
    design = Design.planned(0.05, 0.05, max_pairs=8, look_every=1, spending="pocock")
    same = [0.001, -0.002, 0.0015, -0.001, 0.0005, 0.0, -0.0005, 0.001]
    looks = decide(design, same)
    assert looks[-1].verdict == Verdict.EQUIVALENT and looks[-1].pairs < 8
    assert all(k.verdict == Verdict.GO_ON for k in looks[:-1])
    assert looks[-1].low > -0.05 and looks[-1].high < 0.05
    better = [0.30, 0.32, 0.29, 0.31, 0.30, 0.33]
    assert decide(design, better)[-1].verdict == Verdict.DIFFERENCE
    noisy = [0.2, -0.2, 0.25, -0.15, 0.1, -0.3, 0.2, -0.1]
    assert [k.verdict for k in decide(design, noisy)][-1] == Verdict.NO_VERDICT
    assert decide(design, [0.0, 0.0, 0.0])[-1].verdict == Verdict.GO_ON  # no spread: no answer
    assert decide(design, noisy[:4])[-1].verdict == Verdict.GO_ON


def test_the_bounds_are_the_same_each_time_and_a_look_every_k_pairs_ends_at_the_largest():
    rule = StoppingRule(arms=ARMS, margin=0.1, look_every=3, max_pairs=10)
    design = rule.design(seeds=12)
    assert design.looks == (3, 6, 9, 10)
    assert design == StoppingRule(arms=ARMS, margin=0.1, look_every=3, max_pairs=10).design(99)


def test_a_sequential_sweep_queues_seed_by_seed_and_bad_rules_get_422_naming_the_field(tmp_path):
    with client_for(tmp_path) as api:
        bad = {
            ("stopping_rule", "arms"): sweep_body(arms=["maml-spsa-track", "maml"]),
            ("stopping_rule", "margin"): sweep_body(margin=0),
            ("stopping_rule", "max_pairs"): sweep_body(seeds=4, max_pairs=5),
            ("stopping_rule", "alpha"): sweep_body(alpha=0.7),
            ("tasks",): {**sweep_body(), "tasks": ["reach-v3", "push-v3"]},
            ("algorithms",): {**sweep_body(), "algorithms": [*ARMS, "maml-spsa-track"]},
            ("settings", "final_test_tasks"): {
                **sweep_body(),
                "settings": {**TINY_FIELDS, "final_test_tasks": 0},
            },
        }
        for field, body in bad.items():
            response = api.post("/sweeps", json=body)
            assert response.status_code == 422, (field, response.text)
            assert any(tuple(e["loc"][1:3]) == field[:2] for e in response.json()["detail"]), (
                field,
                response.json(),
            )
        assert api.get("/experiments").json()["total"] == 0

        created = api.post("/sweeps", json=sweep_body(seeds=5, max_pairs=4))
        assert created.status_code == 201, created.text
        sweep = created.json()
        order = [
            (e["seed"], e["algorithm"]) for e in sorted(sweep["experiments"], key=lambda e: e["id"])
        ]
        assert order == [(s, arm) for s in range(4) for arm in ARMS]
        state = sweep["sequential"]
        assert state["state"] == "running" and state["verdict"] == "go on"
        assert state["planned_looks"] == [2, 3, 4] and state["looks"] == []

        # The rule is fixed: a change is refused and nothing moves.
        changed = api.patch(f"/sweeps/{sweep['id']}", json={"stopping_rule": {"margin": 0.5}})
        assert changed.status_code == 422
        again = api.get(f"/sweeps/{sweep['id']}").json()
        assert again["request"]["stopping_rule"] == sweep["request"]["stopping_rule"]
        assert again["sequential"]["bounds"] == state["bounds"]


def finish_with_score(session, experiment_id: int, score: float) -> None:
    from service.storage import queue, results
    from service.storage.status import Status

    assert queue.claim_next(session, "w", 60).id == experiment_id
    row = dataclasses.replace(epoch_zero(), final_test_success=score)
    results.record_epoch(session, experiment_id, "w", row, 60, None)
    queue.finish(session, experiment_id, "w", Status.SUCCEEDED, "finished")


def test_a_sweep_stops_itself_when_answered_and_cancels_what_is_left(tmp_path, database_url):
    """Pairs whose difference barely moves: the Pocock design answers "equivalent" at an
    early look; the sweep records it, cancels its queued runs and keeps its finished ones.
    On SQLite and PostgreSQL."""
    from service.storage.db import make_engine, make_sessionmaker

    differences = [0.001, -0.001, 0.0005, 0.0, -0.0005, 0.001, 0.0, 0.0]
    with client_for(tmp_path, database_url=database_url) as api:
        sweep = api.post("/sweeps", json=sweep_body(seeds=8, spending="pocock")).json()
        runs = sorted(sweep["experiments"], key=lambda e: e["id"])
        design = StoppingRule(arms=ARMS, margin=0.05, spending="pocock").design(8)
        expected = decide(design, differences)[-1]
        assert expected.verdict == Verdict.EQUIVALENT and expected.pairs < 8
        sessions = make_sessionmaker(make_engine(database_url))
        with sessions() as session:
            for seed in range(expected.pairs):
                a, b = runs[2 * seed], runs[2 * seed + 1]
                finish_with_score(session, a["id"], 0.5 + differences[seed])
                assert api.get(f"/sweeps/{sweep['id']}").json()["sequential"]["state"] == "running"
                finish_with_score(session, b["id"], 0.5)
        after = api.get(f"/sweeps/{sweep['id']}").json()
        state = after["sequential"]
        assert (state["state"], state["verdict"]) == ("stopped", "equivalent")
        assert state["looks"][-1]["pairs"] == expected.pairs
        assert state["looks"][-1]["high"] == pytest.approx(expected.high)
        assert "equivalent within the margin" in state["summary"]
        assert after["counts"] == {
            "succeeded": 2 * expected.pairs,
            "cancelled": 16 - 2 * expected.pairs,
        }
        cancelled = api.get(f"/experiments/{runs[-1]['id']}").json()
        assert "answered after" in cancelled["history"][-1]["reason"]
        report = api.get(after["links"]["report"].replace("format=html", "format=md")).text
        assert report.startswith("### Stopping rule") and "equivalent within the margin" in report
        assert (
            api.get(after["links"]["report"].replace("format=html", "format=json")).json()[
                "sequential"
            ]["verdict"]
            == "equivalent"
        )
        page = api.get(after["links"]["report"]).text
        assert f"<img src='{after['links']['looks']}'" in page
        figure = api.get(after["links"]["looks"])
        assert figure.headers["content-type"] == "image/svg+xml" and b"<svg" in figure.content


def test_a_whole_sweep_is_cancelled_at_once_and_its_finished_runs_stay(tmp_path):
    """POST /sweeps/{id}/cancel: queued runs cancelled with the reason, a running one asked
    to stop, a finished one kept; once every run has finished, a 409."""
    from service.storage import queue
    from service.storage.db import make_engine, make_sessionmaker
    from service.storage.status import Status

    body = {"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [0, 1, 2, 3]}
    with client_for(tmp_path) as api:
        sweep = api.post("/sweeps", json={**body, "settings": TINY_FIELDS}).json()
        first, second, *_ = sorted(e["id"] for e in sweep["experiments"])
        sessions = make_sessionmaker(make_engine(f"sqlite:///{tmp_path / 'metarl.sqlite'}"))
        with sessions() as session:
            finish_with_score(session, first, 0.5)
            assert queue.claim_next(session, "w", 60).id == second
        cancelled = api.post(f"/sweeps/{sweep['id']}/cancel")
        assert cancelled.status_code == 200, cancelled.text
        assert cancelled.json()["counts"] == {"succeeded": 1, "running": 1, "cancelled": 2}
        running = api.get(f"/experiments/{second}").json()
        assert running["cancel_requested"]
        last = api.get(f"/experiments/{sweep['experiments'][-1]['id']}").json()
        assert last["history"][-1]["reason"] == f"sweep {sweep['id']} cancelled on request"
        with sessions() as session:
            queue.finish(session, second, "w", Status.CANCELLED, "cancelled on request")
        again = api.post(f"/sweeps/{sweep['id']}/cancel")
        assert again.status_code == 409 and "has finished" in again.json()["detail"]


@pytest.mark.subprocess
def test_the_cli_queues_a_sequential_sweep_says_its_state_and_cancels_it(tmp_path):
    from tests.system.conftest import Server, metarl

    server = Server(tmp_path, {"METARL_RUN_WORKERS": "false"}).start()
    try:
        url = ["--url", server.url]
        flags = ["--tasks", "reach-v3", "--algorithms", "maml", "maml-spsa-delta"]
        flags += ["--seeds", "0", "1", "2", "--epochs", "1"]
        rule = '{"arms": ["maml-spsa-delta", "maml"], "margin": 0.05}'
        made = metarl("sweep", *flags, "--stopping-rule", rule, *url)
        assert made.returncode == 0, made.stderr
        assert "6 experiments" in made.stdout
        assert "stopping rule: No look yet: the first is after 2 pairs" in made.stdout
        listed = metarl("list", "--sweep", "1", *url)
        assert "sweep 1, running: No look yet" in listed.stdout, listed.stdout
        cancelled = metarl("cancel", "1", "--sweep", *url)
        assert cancelled.returncode == 0 and "sweep 1: 6 cancelled" in cancelled.stdout
        bad = metarl("sweep", *flags, "--stopping-rule", "[1]", *url)
        assert bad.returncode == 2 and "a JSON object is needed" in bad.stderr
        assert "Traceback" not in bad.stderr
        unfit = metarl("sweep", *flags, "--stopping-rule", '{"arms": ["maml"], "margin": 0}', *url)
        assert unfit.returncode != 0 and "margin" in unfit.stderr + unfit.stdout
        assert "Traceback" not in unfit.stderr
    finally:
        server.stop()
