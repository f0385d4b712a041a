"""Where the learner runs: the same meta-update in this process, in a Ray actor, and in plain
subprocesses, to find why the learner actor's update is slower than the in-process one.

    python benchmarks/learner_placement.py --rounds 3 [--curvature gauss-newton]

Every place builds the same synthetic batch (benchmarks/learner.py's, from seed 0) and times
one `meta_update` on it (`exact` curvature unless told), LEARNER_THREADS threads, in
alternating rounds:
  driver      this process;
  actor       a Ray actor (num_cpus=0, the learner actor's options);
  spawn       a fresh process started by multiprocessing, with this process's environment;
  spawn+ray   the same, with the Ray actor's environment (captured inside the actor);
  actor+env   a Ray actor given the driver's environment variables that it lacks or sets
              differently;
  actor+ref   the first actor, handed the batch through Ray's object store (read-only
              arrays in shared memory), as the learner actor gets its episodes;
  spawn+spin  a fresh process whose environment sets no OpenMP wait policy, so that its
              threads spin at barriers as libgomp's default does (300,000 rounds).
Every place but the last runs under the project's wait policy (core/__init__.py): the driver
imports `core` before torch loads. Until it did, its threads spun and it alone ran fast.
Also prints, per place, the niceness, the CPU affinity and the environment variables that
differ from the driver's: what could make one place slower than another.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = str(Path(__file__).resolve().parents[1])  # benchmarks.learner, from any process
OPENMP_WAIT = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")  # how libgomp's threads wait at a barrier


def timed_update(
    tasks: int,
    episodes: int,
    steps: int,
    curvature: str,
    env: dict[str, str] | None,
    batches: Any = None,
) -> float:
    """One meta-update of the synthetic batch (built here, or `batches` as given), in
    seconds (after `env`, if given, replaced this process's environment; before torch loads)."""
    if env is not None:
        os.environ.clear()
        os.environ.update(env)
    sys.path.insert(0, ROOT)
    import torch

    from benchmarks.learner import synthetic_batch
    from core.run.learner import LEARNER_THREADS, MetaLearner
    from core.specs.model import ExperimentSpec

    torch.set_num_threads(LEARNER_THREADS)
    pre, post = batches or synthetic_batch(np.random.default_rng(0), tasks, episodes, steps)
    spec = ExperimentSpec(task="reach-v3", meta_batch_size=tasks, curvature=curvature)
    learner = MetaLearner(spec)
    started = time.perf_counter()
    learner.meta_update(post, 0, list(range(tasks)), pre=pre)
    return time.perf_counter() - started


def surroundings() -> dict[str, Any]:
    return {
        "nice": os.nice(0),
        "affinity": sorted(os.sched_getaffinity(0)),
        "env": dict(os.environ),
    }


def in_spawned_process(update: tuple[int, int, int, str], env: dict[str, str]) -> float:
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(timed_update, (*update, env))


def main() -> None:
    sys.path.insert(0, ROOT)
    # Imports `core` before torch: the driver runs under the wait policy every place inherits.
    from benchmarks.learner import batch_parser, synthetic_batch

    parser = batch_parser(__doc__ or "")
    parser.add_argument("--curvature", choices=("exact", "gauss-newton"), default="exact")
    args = parser.parse_args()
    # The batch's size and the curvature: what every place is handed.
    update = (args.tasks, args.episodes, args.steps, args.curvature)

    import ray

    from workers.cluster import connect_ray

    connect_ray()

    @ray.remote(num_cpus=0)
    class Place:
        def surroundings(self) -> dict[str, Any]:
            return surroundings()

        def update(self) -> float:
            return timed_update(*update, None)

        def update_on(self, batches: Any) -> float:
            return timed_update(*update, None, batches)

    driver = surroundings()
    actor = Place.remote()
    actor_seen = ray.get(actor.surroundings.remote())
    actor_env: dict[str, str] = actor_seen["env"]
    missing = {k: v for k, v in driver["env"].items() if actor_env.get(k) != v}
    patched = Place.options(runtime_env={"env_vars": missing}).remote()

    batch_ref = ray.put(synthetic_batch(np.random.default_rng(0), *update[:3]))
    for name, seen in (("driver", driver), ("actor", actor_seen)):
        policy = {k: seen["env"].get(k, "unset") for k in OPENMP_WAIT}
        print(f"{name}: nice {seen['nice']}, affinity {seen['affinity']}, {policy}")
    only_actor = sorted(set(actor_env) - set(driver["env"]))
    changed = sorted(
        k for k in set(actor_env) & set(driver["env"]) if actor_env[k] != driver["env"][k]
    )
    print(
        f"actor's environment: {len(only_actor)} variables the driver lacks, e.g.",
        ", ".join(f"{k}={actor_env[k][:40]}" for k in only_actor if not k.startswith("RAY_"))[:600],
    )
    print("set differently:", ", ".join(f"{k}={actor_env[k][:40]}" for k in changed)[:600])
    print("driver's the actor lacks:", ", ".join(sorted(set(driver["env"]) - set(actor_env)))[:600])

    spinning = {k: v for k, v in driver["env"].items() if k not in OPENMP_WAIT}
    places = {
        "driver": lambda: timed_update(*update, None),
        "actor": lambda: ray.get(actor.update.remote()),
        "spawn": lambda: in_spawned_process(update, dict(driver["env"])),
        "spawn+ray": lambda: in_spawned_process(update, actor_env),
        "actor+env": lambda: ray.get(patched.update.remote()),
        "actor+ref": lambda: ray.get(actor.update_on.remote(batch_ref)),
        "spawn+spin": lambda: in_spawned_process(update, spinning),
    }
    seconds: dict[str, list[float]] = {name: [] for name in places}
    for r in range(args.rounds):
        for name in list(places) if r % 2 == 0 else reversed(places):
            seconds[name].append(places[name]())
    base = statistics.median(seconds["driver"])
    for name, values in seconds.items():
        median = statistics.median(values)
        shown = " ".join(f"{v:.2f}" for v in values)
        print(f"{name:<10} median {median:6.2f} s  x{median / base:4.2f} of driver  ({shown})")
    ray.shutdown()


if __name__ == "__main__":
    main()
