"""What the sampling loop costs on top of the physics, in one process, on one core.

    python benchmarks/sampling_loop.py --task reach-v3 --rounds 5 --profile 12

In alternating rounds, one group of K episodes (500 steps) is collected by
`core.algo.sampling.collect_episodes` (a batched policy forward a step, the noise, the
bookkeeping), then the very actions it took are replayed through `env.step` on the same K
envs with nothing else in the loop. Both step the same states, so their ratio is the share of
the env's own rate that the loop keeps: the ceiling of sampling on one core, before any
scheduling (benchmarks/cpu_shares.py measures what the actors get of the cores). Then the
same episodes on uniform random actions, as benchmarks/throughput.py's raw limit steps
them: the physics' own cost of the policy's actions against those. Last, the same actions
on one env, episode after episode, as the raw limit steps its one env: what stepping K envs
in turn costs the caches. With
--profile N, the N functions of one collected group that take the most time of their own.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time
from collections.abc import Callable
from functools import partial
from typing import TypeVar

import numpy as np
import torch
from metaworld.types import Task

from core.algo.policy import init_params, to_numpy
from core.algo.sampling import EpisodeBatch, Phase, SeedKey, collect_episodes
from core.envs.tasks import Benchmark, TaskRef
from core.specs.model import ExperimentSpec

T = TypeVar("T")


class Loop:
    """K envs of one task class and the policy that steps them."""

    def __init__(self, spec: ExperimentSpec) -> None:
        self.spec = spec
        self.bench = Benchmark(spec.env_config())
        self.envs = [self.bench.make_env(spec.task) for _ in range(spec.episodes_per_task)]
        self.group = self.bench.group(self.envs, spec.task)
        self.policy = spec.policy_config()
        self.params = to_numpy(init_params(self.policy, spec.seed))

    def task(self, round_: int) -> Task:
        return self.bench.task(TaskRef("train", round_ % 50))

    def collect(self, round_: int) -> EpisodeBatch:
        seed = SeedKey(self.spec.seed, round_, Phase.TRAIN_PRE, 0)
        steps = self.spec.max_episode_steps
        return collect_episodes(
            self.group, self.task(round_), self.policy, self.params, seed, steps
        )

    def replay(self, round_: int, actions: np.ndarray) -> None:
        """Episodes of the round's task stepped by env.step alone, on the given actions
        [K, H, action_dim]."""
        task = self.task(round_)
        for env in self.envs:
            env.set_task(task)
            env.reset()
        for t in range(self.spec.max_episode_steps):
            for e, env in enumerate(self.envs):
                env.step(actions[e, t])

    def replay_on_one_env(self, round_: int, actions: np.ndarray) -> None:
        """The same episodes one after another on the first env alone, as the raw limit
        steps its env: the K envs' states no longer take turns in the caches."""
        task, env = self.task(round_), self.envs[0]
        for episode in actions:
            env.set_task(task)
            env.reset()
            for action in episode:
                env.step(action)


def steps_per_second(n_steps: int, run: Callable[[], T]) -> tuple[float, T]:
    started = time.perf_counter()
    result = run()
    return n_steps / (time.perf_counter() - started), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="reach-v3")
    parser.add_argument("--env-backend", default="metaworld", choices=("metaworld", "fast"))
    parser.add_argument("--episodes", type=int, default=10, help="K, envs stepped side by side")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--profile", type=int, default=0, metavar="N")
    args = parser.parse_args()

    torch.set_num_threads(1)  # as a rollout actor runs
    spec = ExperimentSpec(
        task=args.task, env_backend=args.env_backend, episodes_per_task=args.episodes
    )
    loop = Loop(spec)
    n_steps = args.episodes * spec.max_episode_steps
    loop.collect(0)  # warm-up: first-call costs out of the rounds
    rng = np.random.default_rng(0)
    looped, raw, uniform, one_env = [], [], [], []
    for r in range(args.rounds):
        rate, batch = steps_per_second(n_steps, partial(loop.collect, r))
        looped.append(rate)
        taken = np.clip(batch.actions, -1.0, 1.0)
        raw.append(steps_per_second(n_steps, partial(loop.replay, r, taken))[0])
        random_actions = rng.uniform(-1, 1, size=taken.shape).astype(np.float32)
        uniform.append(steps_per_second(n_steps, partial(loop.replay, r, random_actions))[0])
        one_env.append(steps_per_second(n_steps, partial(loop.replay_on_one_env, r, taken))[0])
    print(f"{args.task} ({args.env_backend}), K={args.episodes}, {args.rounds} rounds:")
    print(f"  env.step, its actions    {statistics.median(raw):8.0f} steps/s")
    print(f"  collect_episodes         {statistics.median(looped):8.0f} steps/s")
    print(f"  env.step, uniform        {statistics.median(uniform):8.0f} steps/s")
    print(f"  env.step, one env        {statistics.median(one_env):8.0f} steps/s")
    ratios = [a / b for a, b in zip(looped, raw, strict=True)]
    physics = [a / b for a, b in zip(uniform, raw, strict=True)]
    alone = [a / b for a, b in zip(one_env, raw, strict=True)]
    for label, values in (
        ("loop / its actions", ratios),
        ("uniform / its actions", physics),
        ("one env / K envs", alone),
    ):
        rounds = " ".join(f"{x:.3f}" for x in values)
        print(f"  {label:23}  {statistics.median(values):8.3f} (rounds: {rounds})")
    if args.profile:
        profile = cProfile.Profile()
        profile.runcall(loop.collect, args.rounds)
        pstats.Stats(profile).sort_stats("tottime").print_stats(args.profile)


if __name__ == "__main__":
    main()
