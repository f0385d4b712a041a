"""Scoring a trained policy on the held-out goals, two ways.

1. **Meta-World's own protocol** (`metaworld.evaluation.metalearning_evaluation`): vector
   envs on the test split, each holding a share of the 50 test goals; per evaluation round
   every env draws a goal, the agent collects `K` adaptation episodes with theta, takes
   the inner step theta'_e = theta - alpha grad L_in(theta; D_e), and is scored on
   `evaluation_episodes` episodes with terminate-on-success. That evaluator counts the
   first episodes to *finish* in each env, and a successful episode ends early, so
   successes are counted first: its number is biased upwards when success is partial.
2. **A per-goal count**: each of the 50 test goals once, K adaptation episodes, one inner
   step, then K full post-adaptation episodes; success is "the first of them succeeds"
   (one episode per goal, nothing counted by finishing order) and, beside it, the mean
   over all K (the statistic of the experiment's own final meta-test, on fresh noise).

Both use the experiment's inner step (`MetaLearner.adapt`: its advantages, baseline and
inner learning rate) and sample actions from the Gaussian policy as in training.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch

from core import streams
from core.algo.policy import NumpyParams, action_mean, from_numpy, log_std
from core.algo.sampling import EpisodeBatch, Phase
from core.envs.tasks import TASK_SETS, TaskRef, n_tasks, set_classes
from core.run.experiment import adapt_and_sample, local_sampler
from core.run.learner import MetaLearner
from core.specs.model import ExperimentSpec


def trained_learner(spec: ExperimentSpec, theta: NumpyParams) -> MetaLearner:
    """A learner holding the trained theta: what adapts in both protocols."""
    learner = MetaLearner(spec)
    learner.theta = {k: v.clone() for k, v in from_numpy(theta).items()}
    return learner


class MetaWorldAgent:
    """The experiment's policy and inner step behind Meta-World's `MetaLearningAgent`.

    `adapt_action` and `eval_action` sample a ~ N(mu_theta'(s), sigma^2) per env (each env
    with its own adapted parameters after `adapt`); `eval_action` clips to the action box.
    """

    def __init__(self, learner: MetaLearner, n_envs: int, episode_steps: int) -> None:
        self.learner = learner
        self.n_envs = n_envs
        self.episode_steps = episode_steps
        self.episodes = learner.spec.episodes_per_task
        self.noise = streams.evaluation_noise(learner.spec.seed)
        self.init()

    def init(self) -> None:
        self._use([self.learner.policy_params()] * self.n_envs)
        self.timesteps: list[Any] = []  # metaworld.evaluation.Timestep

    def _use(self, params: list[NumpyParams]) -> None:
        """Each env's parameters, and their tensors and sigma, built once, not every step."""
        self.params = params
        tensors = [from_numpy(p) for p in params]
        self._acting = [(theta, log_std(theta).exp().numpy()) for theta in tensors]

    def _sample(self, observations: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(observations, dtype=torch.float32)
        actions = np.empty((self.n_envs, self.learner.policy.action_dim), dtype=np.float32)
        with torch.inference_mode():
            for e, (theta, std) in enumerate(self._acting):
                mean = action_mean(self.learner.policy, theta, obs[e : e + 1])[0].numpy()
                actions[e] = mean + std * self.noise.standard_normal(mean.shape, np.float32)
        return actions

    def adapt_action(self, observations: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        return self._sample(observations), {}

    def step(self, timestep: Any) -> None:  # metaworld.evaluation.Timestep
        self.timesteps.append(timestep)

    def adapt(self) -> None:
        """theta'_e from each env's first K episodes (all full length: no early ends)."""
        steps = self.episodes * self.episode_steps
        assert len(self.timesteps) >= steps, "fewer adaptation steps than K full episodes"
        kept = self.timesteps[:steps]

        def per_env(field: str, dims: tuple[int, ...]) -> np.ndarray:
            stacked = np.stack([getattr(t, field) for t in kept], axis=1)  # [E, steps, ...]
            return stacked.reshape(self.n_envs, self.episodes, self.episode_steps, *dims)

        obs_dim, action_dim = self.learner.policy.obs_dim, self.learner.policy.action_dim
        observations = per_env("observation", (obs_dim,)).astype(np.float32)
        actions = per_env("action", (action_dim,)).astype(np.float32)
        rewards = per_env("reward", ()).astype(np.float32)
        batches = [
            EpisodeBatch(observations[e], actions[e], rewards[e], np.zeros(self.episodes, bool))
            for e in range(self.n_envs)
        ]
        self._use(self.learner.adapt(batches))
        self.timesteps = []

    def eval_action(self, observations: np.ndarray) -> np.ndarray:
        clipped: np.ndarray = np.clip(self._sample(observations), -1.0, 1.0)
        return clipped

    def reset(self, env_mask: np.ndarray) -> None:
        """Nothing to reset: the policy has no memory within an episode."""


@dataclass(frozen=True)
class MetaWorldScore:
    success: float
    mean_return: float
    rounds: int
    envs: int
    evaluation_episodes: int


def metaworld_score(
    spec: ExperimentSpec,
    theta: NumpyParams,
    rounds: int = 10,
    envs: int = 10,
    evaluation_episodes: int = 3,
) -> MetaWorldScore:
    """Meta-World's `metalearning_evaluation` on the test goals of the experiment's seed.

    For ML1 `envs` must divide the 50 test goals, for a task set be a multiple of its
    held-out classes (Meta-World deals the goals, and the classes, out evenly to the envs).
    """
    from metaworld.evaluation import metalearning_evaluation

    if spec.task in TASK_SETS:
        classes = len(set_classes(spec.task, "test"))
        if envs % classes:
            raise ValueError(f"envs must be a multiple of {spec.task}'s {classes} test classes")
        named: dict[str, Any] = {"id": f"Meta-World/{spec.task}-test"}
    else:
        goals = n_tasks(spec.task, "test")
        if goals % envs:
            raise ValueError(f"envs must divide the {goals} test goals, got {envs}")
        named = {"id": "Meta-World/ML1-test", "env_name": spec.task}
    vector = cast(
        gym.vector.SyncVectorEnv,
        gym.make_vec(
            **named,
            seed=spec.seed,
            meta_batch_size=envs,
            max_episode_steps=spec.max_episode_steps,
            vector_strategy="sync",
        ),
    )
    try:
        agent = MetaWorldAgent(trained_learner(spec, theta), envs, spec.max_episode_steps)
        success, mean_return, _ = metalearning_evaluation(
            agent,
            vector,
            num_evals=rounds,
            adaptation_steps=1,
            adaptation_episodes=spec.episodes_per_task,
            evaluation_episodes=evaluation_episodes,
        )
    finally:
        vector.close()
    return MetaWorldScore(success, mean_return, rounds, envs, evaluation_episodes)


@dataclass(frozen=True)
class PerGoalScore:
    first_episode_success: float  # each goal once: the first post-adaptation episode
    mean_success: float  # over all K post-adaptation episodes of every goal
    goals: int


def per_goal_score(spec: ExperimentSpec, theta: NumpyParams) -> PerGoalScore:
    """Every test goal once: K episodes, one inner step, K episodes after it."""
    goals = [TaskRef("test", i) for i in range(n_tasks(spec.task, "test"))]
    learner = trained_learner(spec, theta)
    phases = (Phase.EVALUATE_PRE, Phase.EVALUATE_POST)
    _, post = adapt_and_sample(spec, local_sampler(spec), learner, goals, 0, phases)
    first = np.array([batch.successes[0] for batch in post])
    return PerGoalScore(
        first_episode_success=float(first.mean()),
        mean_success=float(np.mean([batch.success_rate for batch in post])),
        goals=len(goals),
    )
