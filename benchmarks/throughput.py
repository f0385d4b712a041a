"""Sampling throughput: the raw environment, the paper's runner, and this project's Ray path.

    python benchmarks/throughput.py --tasks reach-v3 push-v3 --rounds 3

For each task, in alternating rounds (the machine is shared; medians are quoted):
  1. limit: raw `env.step` with random actions, one process per core, summed;
  2. paper: one process, one env, one policy forward per step (the paper's Runner);
  3. ray:   this project's RaySampler, one epoch phase (T tasks x K episodes x 500 steps)
            with the policy in the loop, on all cores;
and the learner's share of an epoch (two sampling phases plus one meta-update).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

import numpy as np
import torch

from core.envs import ML1Benchmark, TaskRef, sample_train_tasks
from core.policy import init_params, to_numpy
from core.sampling import Phase, RolloutRequest, SeedKey, collect_episodes
from core.spec import ExperimentSpec

HORIZON = 500


def raw_env_steps(task_name: str, n_steps: int, seed: int) -> float:
    bench = ML1Benchmark(task_name, seed)
    env = bench.make_env()
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(n_steps, 4)).astype(np.float32)
    env.set_task(bench.task(TaskRef("train", seed % 50)))
    env.reset()
    started = time.perf_counter()
    for t in range(n_steps):
        if t % HORIZON == 0 and t:
            env.reset()
        env.step(actions[t])
    return n_steps / (time.perf_counter() - started)


def limit(task_name: str, n_steps: int, processes: int) -> float:
    with mp.get_context("spawn").Pool(processes) as pool:
        rates = pool.starmap(raw_env_steps, [(task_name, n_steps, i) for i in range(processes)])
    return sum(rates)


def paper_runner(spec: ExperimentSpec, episodes: int) -> float:
    """One env, one forward per step: the same code path with K = 1."""
    torch.set_num_threads(1)
    bench = ML1Benchmark(spec.task, spec.seed)
    env = bench.make_env()
    policy = spec.policy_config()
    params = to_numpy(init_params(policy, spec.seed))
    started = time.perf_counter()
    for e in range(episodes):
        seed = SeedKey(spec.seed, 0, Phase.TRAIN_PRE, e)
        collect_episodes([env], bench.task(TaskRef("train", e)), policy, params, seed, HORIZON)
    return episodes * HORIZON / (time.perf_counter() - started)


def ray_phase(spec: ExperimentSpec, sampler, learner) -> tuple[float, float, float]:
    """Steps/s of the two sampling phases of one epoch, and the learner's seconds."""
    tasks = sample_train_tasks(50, spec.meta_batch_size, spec.seed, 0)
    theta = learner.policy_params()
    started = time.perf_counter()
    pre = sampler.sample(
        [
            RolloutRequest(t, theta, SeedKey(spec.seed, 0, Phase.TRAIN_PRE, i))
            for i, t in enumerate(tasks)
        ]
    )
    pre_seconds = time.perf_counter() - started
    adapted = learner.adapt(pre)
    started = time.perf_counter()
    post = sampler.sample(
        [
            RolloutRequest(t, p, SeedKey(spec.seed, 0, Phase.TRAIN_POST, i))
            for i, (t, p) in enumerate(zip(tasks, adapted, strict=True))
        ]
    )
    post_seconds = time.perf_counter() - started
    started = time.perf_counter()
    learner.meta_update(pre, post, 0, [t.index for t in tasks])
    learn_seconds = time.perf_counter() - started
    steps = sum(b.n_steps for b in pre)
    return steps / pre_seconds, pre_seconds + post_seconds, learn_seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["reach-v3", "push-v3"])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--raw-steps", type=int, default=10_000, help="per process, per round")
    p.add_argument("--paper-episodes", type=int, default=10)
    p.add_argument("--cpus", type=int, default=None, help="default: all cores")
    args = p.parse_args()

    import ray

    from workers.cluster import cluster_cpus, connect_ray
    from workers.learner import RemoteLearner
    from workers.rollout import RaySampler

    connect_ray(num_cpus=args.cpus)
    cpus = cluster_cpus()
    print(f"cores used: {cpus}; {args.rounds} alternating rounds, medians\n")
    header = (
        f"{'task':<16}{'1 limit':>10}{'2 paper':>10}{'3 ray':>10}{'3/1':>7}{'3/2':>7}"
        f"{'learn share':>13}{'epoch s':>9}"
    )
    lines = []
    for task in args.tasks:
        spec = ExperimentSpec(task=task)  # standard preset: T=10, K=10, 500 steps
        sampler = RaySampler(spec, cpus)
        learner = RemoteLearner(spec)
        sampler.node_ids()  # wait until the actors are up
        limits, papers, rays, shares, epochs = [], [], [], [], []
        for _ in range(args.rounds):
            limits.append(limit(task, args.raw_steps, cpus))
            papers.append(paper_runner(spec, args.paper_episodes))
            rate, sample_s, learn_s = ray_phase(spec, sampler, learner)
            rays.append(rate)
            shares.append(learn_s / (sample_s + learn_s))
            epochs.append(sample_s + learn_s)
        sampler.shutdown()
        learner.shutdown()
        m = statistics.median
        lines.append(
            f"{task:<16}{m(limits):>10.0f}{m(papers):>10.0f}{m(rays):>10.0f}"
            f"{m(rays) / m(limits):>7.2f}{m(rays) / m(papers):>7.2f}"
            f"{m(shares):>13.2f}{m(epochs):>9.1f}"
        )
        print(header, *lines, sep="\n", flush=True)
        print()
    ray.shutdown()
    print("env steps per second; 'epoch s' = two sampling phases + one meta-update (no meta-test)")


if __name__ == "__main__":
    main()
