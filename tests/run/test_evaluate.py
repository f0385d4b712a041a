"""Scoring a trained policy: the agent behind Meta-World's evaluator, and both protocols."""

import numpy as np
from metaworld.evaluation import Timestep

from core.algo.sampling import EpisodeBatch
from core.run.evaluation import MetaWorldAgent, metaworld_score, per_goal_score, trained_learner
from core.run.learner import MetaLearner
from tests.core.conftest import tiny_spec

SPEC = tiny_spec(episodes_per_task=2, max_episode_steps=20)


def test_the_agent_adapts_each_env_on_its_own_first_k_episodes():
    """Steps arrive as [envs]-wide timesteps; env e's first K x H of them are its D_e."""
    envs, k, h = 3, SPEC.episodes_per_task, SPEC.max_episode_steps
    learner = trained_learner(SPEC, MetaLearner(SPEC).policy_params())
    agent = MetaWorldAgent(learner, envs, h)
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((k * h + 5, envs, 39))  # 5 steps past K episodes are ignored
    actions = rng.standard_normal((k * h + 5, envs, 4)).astype(np.float32)
    rewards = rng.random((k * h + 5, envs))
    for t in range(k * h + 5):
        done = np.full(envs, (t + 1) % h == 0)
        agent.step(Timestep(obs[t], actions[t], rewards[t], np.zeros(envs, bool), done, {}))
    agent.adapt()

    for e in range(envs):
        by_hand = EpisodeBatch(
            obs[: k * h, e].reshape(k, h, 39).astype(np.float32),
            actions[: k * h, e].reshape(k, h, 4),
            rewards[: k * h, e].reshape(k, h).astype(np.float32),
            np.zeros(k, bool),
        )
        (expected,) = learner.adapt([by_hand])
        for name, value in expected.items():
            np.testing.assert_array_equal(agent.params[e][name], value, err_msg=f"env {e}")
    assert not np.array_equal(agent.params[0]["b0"], agent.params[1]["b0"])
    agent.init()
    assert all(p is agent.params[0] for p in agent.params) and agent.timesteps == []


def test_both_protocols_score_every_goal_they_are_asked_to():
    theta = MetaLearner(SPEC).policy_params()
    metaworld = metaworld_score(SPEC, theta, rounds=1, envs=5, evaluation_episodes=1)
    assert 0.0 <= metaworld.success <= 1.0 and np.isfinite(metaworld.mean_return)
    assert metaworld.mean_return != 0.0  # the rewards of real episodes came back
    per_goal = per_goal_score(SPEC, theta)
    assert per_goal.goals == 50
    assert round(per_goal.first_episode_success * 50, 9).is_integer()  # a count of 50 goals
    assert 0.0 <= per_goal.mean_success <= 1.0
