"""The batched env path equals Meta-World: recorded episodes replayed through both.

Full 500-step episodes of random actions and of Meta-World's scripted expert (with noise,
shown the goal that ML1 hides from the policy), on train and test goals, several episodes per
group so resets and goal changes are covered. Observations and rewards must agree within
1e-12 (the batched norms may round a last bit otherwise than BLAS), and the success flags must
be identical on every step.
"""

import numpy as np
import pytest
from metaworld.policies import ENV_POLICY_MAP

from core.envs.batched import BatchedEnvs
from core.envs.rewards import CLASSES
from core.envs.tasks import Benchmark, EnvConfig, StepEach, TaskRef
from core.run.experiment import run_in_process
from core.run.metrics import TIMING_COLUMNS
from tests.core.conftest import tiny_spec

COVERED = sorted(CLASSES)
CI_SAMPLE = {"reach-v3", "push-v3", "pick-place-v3"}  # the paper's three
TOLERANCE = 1e-12
K = 3
EPISODES = [
    (TaskRef("train", 0), "random"),
    (TaskRef("test", 5), "expert"),
    (TaskRef("train", 17), "expert"),
    (TaskRef("test", 41), "random"),
]


def actions_for(driver: str, group: StepEach, obs: np.ndarray, expert, rng) -> np.ndarray:
    if driver == "random":
        return rng.uniform(-1, 1, (K, 4)).astype(np.float32)
    actions = []
    for env, seen in zip(group.envs, obs, strict=True):
        shown = seen.copy()
        shown[-3:] = env._target_pos  # ML1 hides the goal from the policy
        noisy = expert.get_action(shown) + 0.1 * rng.standard_normal(4)
        actions.append(np.clip(noisy, -1, 1))
    return np.array(actions, dtype=np.float32)  # as the sampler passes them


def replay(env_class: str) -> dict[str, float]:
    bench = Benchmark(EnvConfig(env_class, seed=3, backend="metaworld"))
    reference = StepEach([bench.make_env(env_class) for _ in range(K)])
    batched = BatchedEnvs([bench.make_env(env_class) for _ in range(K)], env_class)
    expert, rng = ENV_POLICY_MAP[env_class](), np.random.default_rng(0)
    seen = {"obs": 0.0, "reward": 0.0, "successes": 0, "steps": 0}
    for goal, driver in EPISODES:
        task = bench.task(goal)
        obs = reference.reset(task)
        assert np.array_equal(obs, batched.reset(task))
        for _ in range(500):
            actions = actions_for(driver, reference, obs, expert, rng)
            obs, rewards, success = reference.step(actions)
            batched_obs, batched_rewards, batched_success = batched.step(actions)
            seen["obs"] = max(seen["obs"], np.abs(obs - batched_obs).max())
            seen["reward"] = max(seen["reward"], np.abs(rewards - batched_rewards).max())
            assert np.array_equal(success, batched_success)
            seen["successes"] += int(success.sum())
            seen["steps"] += K
    return seen


@pytest.mark.parametrize(
    "env_class", [c if c in CI_SAMPLE else pytest.param(c, marks=pytest.mark.slow) for c in COVERED]
)
def test_replayed_episodes_give_the_same_observations_rewards_and_success(env_class):
    seen = replay(env_class)
    assert seen["obs"] <= TOLERANCE
    assert seen["reward"] <= TOLERANCE
    assert 0 < seen["successes"] < seen["steps"]  # both answers of the check were exercised


def test_a_group_refuses_a_step_past_the_horizon_and_an_uncovered_class():
    bench = Benchmark(EnvConfig("reach-v3", seed=0, backend="batched"))
    group = bench.group([bench.make_env("reach-v3")], "reach-v3")
    with pytest.raises(ValueError, match="reset"):
        group.step(np.zeros((1, 4), dtype=np.float32))  # never reset
    group.reset(bench.task(TaskRef("train", 0)))
    for _ in range(500):
        group.step(np.zeros((1, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="reset"):
        group.step(np.zeros((1, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="does not cover hammer-v3"):
        BatchedEnvs([bench.make_env("reach-v3")], "hammer-v3")


def test_a_batched_run_matches_metaworlds():
    batched, reference = (
        run_in_process(tiny_spec(env_backend=b)) for b in ("batched", "metaworld")
    )
    for row, expected in zip(batched, reference, strict=True):
        for name, value in expected.to_row().items():
            if name not in TIMING_COLUMNS and isinstance(value, float):
                assert row.to_row()[name] == pytest.approx(value, rel=1e-6, abs=1e-9), name
