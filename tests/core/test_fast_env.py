"""The fast env path equals Meta-World: recorded episodes replayed through both.

Episodes of random actions and of Meta-World's scripted expert (with noise, shown the goal
that ML1 hides from the policy) on train and test goals, several episodes per env object
so resets are covered. Rewards, success and every info entry must be identical; the
observations may differ only by rounding in the object quaternion (SciPy vs MuJoCo).
"""

import metaworld
import numpy as np
import pytest
from metaworld.policies import ENV_POLICY_MAP

from core.envs.fast import SCIPY_FRAMES, accelerate
from core.envs.tasks import Benchmark, EnvConfig, TaskRef
from core.run.experiment import run_in_process
from core.run.metrics import TIMING_COLUMNS
from tests.core.conftest import tiny_spec

ALL_TASKS = sorted(metaworld.env_dict.ALL_V3_ENVIRONMENTS)
# CI's sample: the study's three tasks, and one of each other way a task builds its objects
# (two objects; a SciPy quaternion of a site, of a body, of a door handle; a dial's angle).
CI_SAMPLE = {
    "reach-v3", "push-v3", "pick-place-v3", "hammer-v3", "stick-pull-v3",
    "peg-insert-side-v3", "soccer-v3", "door-open-v3", "dial-turn-v3",
}  # fmt: skip
# Tasks whose noisy experts grasp the main object in these episodes (observed: 59-551 touching
# steps each), so the contact test is exercised, not only its "no" answer.
TOUCHED = {
    "hand-insert-v3", "pick-place-v3", "pick-place-wall-v3", "push-back-v3", "push-v3",
    "push-wall-v3", "shelf-place-v3", "stick-pull-v3", "stick-push-v3", "sweep-into-v3",
    "sweep-v3",
}  # fmt: skip
OBS_TOLERANCE = 1e-12  # observed: <= 9e-16, in SciPy-built quaternion entries only
QUATERNIONS = np.r_[7:11, 14:18, 25:29, 32:36]  # both objects', this and the previous frame


def main_object_geom(env) -> int | None:
    """The geom `touching_main_object` tests, where Meta-World 3.1.1 can name it: some tasks
    call MuJoCo's removed `geom_name2id`, others have no `objGeom`; their rewards never ask."""
    try:
        return env._get_id_main_object()
    except (AttributeError, KeyError):
        return None


def record_and_replay(task: str, episodes: list[tuple[TaskRef, str, int]]) -> dict:
    """Run each (goal, random | expert, steps) episode on a metaworld env, replaying its
    actions at once on an accelerated one; return what was compared."""
    bench = Benchmark(EnvConfig(task, seed=3, backend="metaworld"))
    reference, fast = bench.make_env(task), accelerate(bench.make_env(task), task)
    expert, rng = ENV_POLICY_MAP[task](), np.random.default_rng(0)
    main_object = main_object_geom(reference)
    seen = {"max_obs_diff": 0.0, "max_other_diff": 0.0, "successes": 0, "touches": 0}
    for goal, driver, steps in episodes:
        for env in (reference, fast):
            env.set_task(bench.task(goal))
        obs, _ = reference.reset()
        fast_obs, _ = fast.reset()
        for _ in range(steps):
            seen["max_obs_diff"] = max(seen["max_obs_diff"], np.abs(obs - fast_obs).max())
            other = np.delete(np.abs(obs - fast_obs), QUATERNIONS)
            seen["max_other_diff"] = max(seen["max_other_diff"], other.max())
            if driver == "random":
                action = rng.uniform(-1, 1, 4)
            else:
                shown = obs.copy()
                shown[-3:] = reference._target_pos  # ML1 hides the goal from the policy
                action = np.clip(expert.get_action(shown) + 0.1 * rng.standard_normal(4), -1, 1)
            obs, reward, terminated, truncated, info = reference.step(action)
            fast_obs, fast_reward, fast_terminated, fast_truncated, fast_info = fast.step(action)
            assert (reward, terminated, truncated) == (fast_reward, fast_terminated, fast_truncated)
            assert info == fast_info
            if main_object is not None:
                touching = reference.touching_object(main_object)
                assert touching == fast.touching_object(main_object)
                seen["touches"] += int(touching)
            assert np.array_equal(reference.tcp_center, fast.tcp_center)
            seen["successes"] += int(info["success"])
    return seen


@pytest.mark.parametrize(
    "task", [t if t in CI_SAMPLE else pytest.param(t, marks=pytest.mark.slow) for t in ALL_TASKS]
)
def test_replayed_episodes_give_the_same_rewards_success_and_observations(task):
    episodes = [
        (TaskRef("train", 0), "random", 120),
        (TaskRef("test", 5), "expert", 300),
        (TaskRef("train", 17), "expert", 300),
        (TaskRef("test", 41), "random", 80),
    ]
    seen = record_and_replay(task, episodes)
    assert seen["max_obs_diff"] <= OBS_TOLERANCE
    if task not in SCIPY_FRAMES:
        assert seen["max_obs_diff"] == 0.0
    assert seen["max_other_diff"] == 0.0
    assert seen["successes"] > 0  # the success check was exercised, not only failures
    if task in TOUCHED:
        assert seen["touches"] > 0  # and the gripper-object contact test


def test_the_quaternion_takes_scipys_sign_on_every_branch():
    from scipy.spatial.transform import Rotation

    from core.envs.fast import object_quaternion

    rotations = Rotation.random(2000, random_state=0).as_matrix()
    for matrix in rotations:
        expected = Rotation.from_matrix(matrix).as_quat()
        np.testing.assert_allclose(object_quaternion(matrix.reshape(-1)), expected, atol=1e-12)


def test_a_fast_run_matches_metaworlds():
    fast, reference = (run_in_process(tiny_spec(env_backend=b)) for b in ("fast", "metaworld"))
    for row, expected in zip(fast, reference, strict=True):
        for name, value in expected.to_row().items():
            if name not in TIMING_COLUMNS and isinstance(value, float):
                assert row.to_row()[name] == pytest.approx(value, rel=1e-6, abs=1e-9), name
