"""Episode collection: K episodes of one task stepped side by side, one policy forward a step.

Every random number of an episode group comes from `SeedKey` (experiment seed, epoch,
phase, slot), so the episodes do not depend on which process collects them or in what
order, and a group is always stepped as the same batch of K environments, so the
forward pass sees the same input shapes (and gives the same floating-point results)
however the work is split across workers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

import numpy as np
import torch

from core import streams
from core.algo.policy import NumpyParams, PolicyConfig, action_mean, from_numpy, log_std
from core.envs.tasks import Benchmark, EnvConfig, EnvGroup, EpisodeEnvs, TaskRef


class Phase(IntEnum):
    TRAIN_PRE = 0
    TRAIN_POST = 1
    TEST_PRE = 2
    TEST_POST = 3
    FINAL_PRE = 4  # the final meta-test on `final_test_tasks` held-out tasks
    FINAL_POST = 5
    EVALUATE_PRE = 6  # `metarl evaluate`'s per-goal count (core/run/evaluation.py)
    EVALUATE_POST = 7
    TEST_MEAN = 8  # a periodic meta-test's adapted policies acting with their mean action
    FINAL_MEAN = 9  # the same in the final meta-test


@dataclass(frozen=True)
class SeedKey:
    seed: int
    epoch: int
    phase: Phase
    slot: int

    def generator(self) -> np.random.Generator:
        return streams.action_noise(self.seed, self.epoch, int(self.phase), self.slot)


@dataclass
class EpisodeBatch:
    """K equal-length episodes of one task (Meta-World never terminates early)."""

    observations: np.ndarray  # [K, H, obs_dim] float32
    actions: np.ndarray  # [K, H, action_dim] float32, as sampled (unclipped)
    rewards: np.ndarray  # [K, H] float32
    successes: np.ndarray  # [K] bool: info["success"] at any step of the episode

    @property
    def n_episodes(self) -> int:
        return int(self.observations.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.observations.shape[0] * self.observations.shape[1])

    @property
    def success_rate(self) -> float:
        return float(self.successes.mean())

    @property
    def mean_return(self) -> float:
        return float(self.rewards.sum(axis=1).mean())


@dataclass(frozen=True)
class RolloutRequest:
    """One episode group: which task, with which parameters, under which seed, how many of
    the K episodes (None: all K), and whether the policy acts with its mean action."""

    task: TaskRef
    params: NumpyParams
    seed: SeedKey
    episodes: int | None = None
    mean_action: bool = False


FollowUp = Callable[[int, EpisodeBatch], RolloutRequest]
"""(i, the episodes of request i) -> the request that must follow it (e.g. after adapting)."""


class Sampler(Protocol):
    """Collects episode groups; in-process (`LocalSampler`) or on Ray (`workers`)."""

    def sample(self, requests: list[RolloutRequest]) -> list[EpisodeBatch]: ...

    def sample_then(
        self, requests: list[RolloutRequest], follow_up: FollowUp
    ) -> tuple[list[EpisodeBatch], list[EpisodeBatch]]:
        """Each request, then its follow-up, which may start as soon as that one request is
        done (no barrier between the two phases); the results in request order."""
        ...


Watch = Callable[[int, object, bool], None]
"""(step t, the first env after step t, its episode's success so far): e.g. render a frame."""


def collect_episodes(
    group: EnvGroup,
    task: object,
    policy: PolicyConfig,
    params: NumpyParams,
    seed: SeedKey,
    max_episode_steps: int,
    watch: Watch | None = None,
    mean_action: bool = False,
) -> EpisodeBatch:
    """Run the group's K episodes of `task` in lock-step, one batched policy forward a step.

    Actions are a = mu_theta(s) + sigma * eps, eps ~ N(0, I) from the group's seed, or with
    `mean_action` a = mu_theta(s) (Meta-World+'s evaluation). `watch` sees the first
    episode after every step; it must only read the env (rendering does), so the episodes
    are the same with or without it."""
    k = len(group.envs)
    torch_params = from_numpy(params)
    std = log_std(torch_params).exp().numpy()
    shape = (max_episode_steps, k, policy.action_dim)
    noise = (
        np.zeros(shape, np.float32)
        if mean_action
        else seed.generator().standard_normal(shape, dtype=np.float32)
    )

    obs_dim = policy.obs_dim
    observations = np.empty((k, max_episode_steps, obs_dim), dtype=np.float32)
    actions = np.empty((k, max_episode_steps, policy.action_dim), dtype=np.float32)
    rewards = np.empty((k, max_episode_steps), dtype=np.float32)
    successes = np.zeros(k, dtype=bool)

    obs = group.reset(task).astype(np.float32)

    with torch.inference_mode():
        for t in range(max_episode_steps):
            mean = action_mean(policy, torch_params, torch.from_numpy(obs)).numpy()
            action = mean + std * noise[t]
            observations[:, t] = obs
            actions[:, t] = action
            next_obs, rewards[:, t], success = group.step(np.clip(action, -1.0, 1.0))
            successes |= success
            obs = next_obs.astype(np.float32)
            if watch is not None:
                watch(t, group.envs[0], bool(successes[0]))
    return EpisodeBatch(observations, actions, rewards, successes)


@dataclass(frozen=True)
class SamplerConfig:
    """What a sampler, and each rollout actor, takes of a spec: no more."""

    envs: EnvConfig  # the task (or task set), its goals' seed and the env backend
    policy: PolicyConfig
    episodes: int  # K: a group's episodes, per task and phase
    max_episode_steps: int


class LocalSampler:
    """Collects every group in this process, with K environments of each class."""

    def __init__(self, config: SamplerConfig) -> None:
        self.policy = config.policy
        self.max_episode_steps = config.max_episode_steps
        self.envs = EpisodeEnvs(Benchmark(config.envs), config.episodes)

    def sample(self, requests: list[RolloutRequest]) -> list[EpisodeBatch]:
        return [
            collect_episodes(
                *self.envs.for_task(r.task, r.episodes),
                self.policy,
                r.params,
                r.seed,
                self.max_episode_steps,
                mean_action=r.mean_action,
            )
            for r in requests
        ]

    def sample_then(
        self, requests: list[RolloutRequest], follow_up: FollowUp
    ) -> tuple[list[EpisodeBatch], list[EpisodeBatch]]:
        first = self.sample(requests)
        return first, self.sample([follow_up(i, b) for i, b in enumerate(first)])


def success_rate(batches: list[EpisodeBatch]) -> float:
    return float(np.mean([b.success_rate for b in batches]))


def mean_return(batches: list[EpisodeBatch]) -> float:
    return float(np.mean([b.mean_return for b in batches]))
