"""Rollout actors and the learner on a real Ray runtime."""

import json
import os
import re
import secrets
import subprocess
import sys
import threading
import time
from datetime import datetime

import pytest
import ray

from core.algo.sampling import Phase
from core.run.experiment import run_in_process
from core.run.metrics import TIMING_COLUMNS
from core.specs.presets import TINY_FIELDS
from service.cli.client import ApiClient
from service.cli.local import free_port, kill_tree
from tests.conftest import ROOT, wait_for
from tests.core.conftest import tiny_spec
from tests.system.conftest import Server, metarl, most_at_once, tiny_flags
from workers.cluster import Reservation
from workers.runner import ExperimentRunner

pytestmark = [pytest.mark.ray]

SPEC = tiny_spec(
    algorithm="maml-spsa-delta",
    epochs=3,
    meta_batch_size=4,
    episodes_per_task=2,
    max_episode_steps=40,
)


def values(rows):
    return [{k: v for k, v in r.to_row().items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def in_process_reference():
    return values(run_in_process(SPEC))


@pytest.mark.parametrize("n_workers", [1, 2])
def test_metrics_do_not_depend_on_the_number_of_rollout_actors(
    local_ray, in_process_reference, n_workers
):
    with ExperimentRunner(SPEC, rollout_workers=n_workers) as runner:
        assert len(runner.sampler.workers) == n_workers
        assert values(runner.epochs()) == in_process_reference


def test_metaworlds_own_envs_and_a_shorter_meta_test_are_as_reproducible_across_actors(
    local_ray,
):
    update = {
        "env_backend": "metaworld",
        "test_episodes": 1,
        "final_test_episodes": 1,
        "test_actions": "both",  # the mean-action episodes too
    }
    spec = SPEC.model_copy(update={**update, "epochs": 2})
    with ExperimentRunner(spec, rollout_workers=2) as runner:
        assert values(runner.epochs()) == values(run_in_process(spec))


def test_a_task_is_adapted_and_resampled_while_other_tasks_are_still_sampled(local_ray):
    """No barrier between the phases: 3 tasks on 2 actors, so after the first two pre groups
    one actor starts task 2's pre group and the other, at once, a post group. Only the second
    epoch counts: in the first, one actor may start its first group late (its own start-up),
    and that stagger, not the sampler, decides the order. Groups are 1000 steps (~0.5 s), so
    the margin, about one group, outlasts an adaptation and the jitter of a loaded machine."""
    spec = tiny_spec(
        epochs=2,
        meta_batch_size=3,
        episodes_per_task=4,
        max_episode_steps=250,
        n_test_tasks=1,
        final_test_tasks=0,
    )
    with ExperimentRunner(spec, rollout_workers=2) as runner:
        list(runner.epochs())
        spans = [s for w in runner.sampler.workers for s in ray.get(w.recent_spans.remote())]
    train = [
        s for s in spans if s[0].epoch == 1 and s[0].phase in (Phase.TRAIN_PRE, Phase.TRAIN_POST)
    ]
    assert len(train) == 6
    last_pre_end = max(end for key, _, end in train if key.phase is Phase.TRAIN_PRE)
    first_post_start = min(start for key, start, _ in train if key.phase is Phase.TRAIN_POST)
    assert first_post_start < last_pre_end


def test_more_rollout_actors_than_cpus_are_capped_instead_of_waiting_forever(local_ray):
    with ExperimentRunner(tiny_spec(epochs=1), rollout_workers=5) as runner:
        assert len(runner.sampler.workers) == 2
        assert len(list(runner.epochs())) == 1


def test_a_reservation_holds_its_cpus_for_its_actors_until_released(local_ray):
    # `ray.kill` is asynchronous: the actors of the tests before give their CPUs back when
    # their processes are gone, which on a loaded machine took over 30 s once.
    wait_for(lambda: ray.available_resources().get("CPU") == 2, 120, what="the 2 CPUs free")
    first, second = Reservation(2), Reservation(1)
    try:
        assert first.wait(30)
        assert not second.wait(1)  # both CPUs of the local Ray are held
        with ExperimentRunner(tiny_spec(epochs=1), reservation=first) as runner:
            assert len(runner.sampler.workers) == 2
            assert len(list(runner.epochs())) == 1
        first.release()
        assert second.wait(30)
    finally:
        first.release()
        second.release()


def kill_after(delay: float, target) -> threading.Thread:
    thread = threading.Thread(target=lambda: (time.sleep(delay), ray.kill(target())))
    thread.start()
    return thread


def test_a_killed_rollout_actor_is_replaced_and_changes_nothing(local_ray, in_process_reference):
    with ExperimentRunner(SPEC, rollout_workers=2) as runner:
        rows, killer = [], None
        for m in runner.epochs():
            rows.append(m)
            if killer is None:  # kill during the next epoch's sampling
                killer = kill_after(0.05, lambda: runner.sampler.workers[0])
        killer.join()
        assert runner.sampler.replacements == 1
        assert values(rows) == in_process_reference


def test_a_killed_learner_is_rebuilt_from_the_last_epoch(local_ray, in_process_reference):
    with ExperimentRunner(SPEC, rollout_workers=2) as runner:
        rows, killer = [], None
        for m in runner.epochs():
            rows.append(m)
            if killer is None:
                killer = kill_after(0.05, lambda: runner.learner.actor)
        killer.join()
        assert runner.learner_restarts == 1
        assert values(rows) == in_process_reference


def ray_node(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    env = {**os.environ, "RAY_worker_niceness": "0", **(env or {})}
    env.pop("RAY_ADDRESS", None)
    return subprocess.Popen(
        [
            os.path.join(os.path.dirname(sys.executable), "ray"),
            "start",
            "--block",
            "--num-cpus=1",
            "--disable-usage-stats",
            *args,
        ],
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


PLACEMENT_SCRIPT = """
import json
from tests.core.conftest import tiny_spec
from workers.cluster import connect_ray
from workers.cluster import Reservation
from workers.runner import ExperimentRunner
connect_ray()
with ExperimentRunner(tiny_spec(epochs=1), rollout_workers=2) as runner:
    rows = list(runner.epochs())
    print(json.dumps({"nodes": runner.sampler.node_ids(), "epochs": len(rows)}))
"""


@pytest.fixture(scope="module")
def two_node_cluster():
    """A loopback Ray cluster started with `ray start` and token authentication on: a head
    and a worker, 1 CPU each. Yields the environment a driver needs to join it."""
    port = free_port()
    access = {
        "RAY_ADDRESS": f"127.0.0.1:{port}",
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": secrets.token_hex(32),
    }
    token = {k: access[k] for k in ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN")}
    head = "--head", f"--port={port}", "--node-ip-address=127.0.0.1", "--include-dashboard=false"
    nodes = [ray_node(*head, env=token)]
    try:
        time.sleep(5)
        nodes.append(
            ray_node(f"--address={access['RAY_ADDRESS']}", "--node-ip-address=127.0.0.1", env=token)
        )
        check = [
            sys.executable,
            "-c",
            "import ray; ray.init(); "
            "import sys; sys.exit(len([n for n in ray.nodes() if n['Alive']]) != 2)",
        ]
        deadline = time.time() + 60
        while (
            subprocess.run(
                check, env={**os.environ, **access}, cwd=ROOT, capture_output=True
            ).returncode
            != 0
        ):
            assert time.time() < deadline, "the second node never joined"
            time.sleep(2)
        yield access
    finally:
        for node in reversed(nodes):  # kill -9: a graceful `ray start` shutdown takes ~35 s
            kill_tree(node)


def test_a_node_or_a_pool_without_the_clusters_token_is_refused(two_node_cluster, tmp_path):
    stranger = ray_node(
        f"--address={two_node_cluster['RAY_ADDRESS']}",
        "--node-ip-address=127.0.0.1",
        env={"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)},
    )
    try:
        assert stranger.wait(timeout=120) != 0  # `ray start` gives up: it never joins
    finally:
        kill_tree(stranger)
    alive = subprocess.run(
        [
            sys.executable,
            "-c",
            "import ray; ray.init(); print(sum(n['Alive'] for n in ray.nodes()))",
        ],
        env={**os.environ, **two_node_cluster},
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert alive.stdout.strip().splitlines()[-1] == "2"

    wrong = {**two_node_cluster, "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    for env in (wrong, {"RAY_ADDRESS": two_node_cluster["RAY_ADDRESS"]}):
        refused = metarl("worker", "--data-dir", str(tmp_path), env=env, timeout=120)
        assert refused.returncode == 2, refused.stderr[-3000:]
        message = refused.stderr.strip().splitlines()[-1]
        assert "refused this pool" in message and "RAY_AUTH_TOKEN" in message, message


def test_two_node_cluster_on_loopback_through_ray_address(two_node_cluster, tmp_path):
    env = two_node_cluster
    placed = subprocess.run(
        [sys.executable, "-c", PLACEMENT_SCRIPT],
        env={**os.environ, **env},
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert placed.returncode == 0, placed.stderr[-3000:]
    report = json.loads(placed.stdout.strip().splitlines()[-1])
    assert report["epochs"] == 1 and len(set(report["nodes"])) == 2

    out = tmp_path / "cluster-run"
    result = metarl("run", *tiny_flags(), "--rollout-workers", "2", "--out", str(out), env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    assert len((out / "metrics.csv").read_text().strip().splitlines()) == 3


def test_a_pool_refuses_a_cluster_whose_node_runs_another_mujoco(tmp_path):
    """The node's workers see a mujoco 0.0.1 distribution first on their path: the version
    check reads what that node would import, and `metarl worker` refuses to join."""
    shadow = tmp_path / "shadow"
    (shadow / "mujoco-0.0.1.dist-info").mkdir(parents=True)
    (shadow / "mujoco-0.0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: mujoco\nVersion: 0.0.1\n"
    )
    port = free_port()
    head = ray_node(
        "--head",
        f"--port={port}",
        "--node-ip-address=127.0.0.1",
        "--include-dashboard=false",
        env={"PYTHONPATH": f"{shadow}{os.pathsep}{ROOT}"},
    )
    try:
        time.sleep(5)
        joined = metarl(
            "worker",
            "--ray-address",
            f"127.0.0.1:{port}",
            "--data-dir",
            str(tmp_path / "data"),
            timeout=180,
        )
    finally:
        kill_tree(head)
    assert joined.returncode == 2, joined.stderr[-3000:]
    message = joined.stderr.strip().splitlines()[-1]
    assert re.match(r"error: node \S+ differs from this pool", message), message
    assert "mujoco 0.0.1 there" in message and "Traceback" not in joined.stderr


def test_max_running_auto_runs_as_many_experiments_as_the_cluster_places(
    two_node_cluster, tmp_path
):
    """2 nodes x 1 CPU, one rollout actor each, a CPU each: a sweep of 4 runs 2 at a time,
    never 3."""
    env = {
        **two_node_cluster,
        "METARL_MAX_RUNNING": "auto",
        "METARL_ROLLOUT_WORKERS": "1",
        "METARL_EXPERIMENTS_PER_CPU": "1",
    }
    server = Server(tmp_path, env, own_ray=False).start()
    try:
        client = ApiClient(server.url)
        settings = {**TINY_FIELDS, "epochs": 3, "max_episode_steps": 60, "eval_every": 0}
        sweep = client.sweep(
            {
                "tasks": ["reach-v3"],
                "algorithms": ["maml"],
                "seeds": [0, 1, 2, 3],
                "settings": settings,
            }
        )

        def finished():
            counts = client.sweep_status(sweep["id"])["counts"]
            assert counts.get("failed", 0) == 0, counts
            return counts.get("succeeded") == 4

        wait_for(finished, timeout=400, what="the sweep to finish")
        runs = client.experiments(sweep=sweep["id"])["items"]
    finally:
        server.stop()
    intervals = [
        (datetime.fromisoformat(r["started_at"]), datetime.fromisoformat(r["finished_at"]))
        for r in runs
    ]
    assert most_at_once(intervals) == 2, intervals
    assert "started with 2 slots" in server.log.read_text()
