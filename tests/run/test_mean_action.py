"""Meta-tests scored both ways (`test_actions`, and always in the final one): the adapted
policies sampling as in training, and acting with their mean action (Meta-World+'s
protocol); the sampled columns stay what they were; the policy's std in every row."""

import numpy as np
import pytest
import torch

from core.algo.policy import action_mean, from_numpy, init_params, to_numpy
from core.algo.sampling import Phase
from core.envs.tasks import TaskRef
from core.run.experiment import local_sampler, rollout_request, run_in_process
from core.run.metrics import TIMING_COLUMNS
from tests.core.conftest import tiny_spec

MEAN_COLUMNS = {
    "test_success_mean_action",
    "test_return_mean_action",
    "test_success_by_class_mean_action",
    "final_test_success_mean_action",
    "final_test_return_mean_action",
    "final_test_success_by_class_mean_action",
}


def values(rows, drop=frozenset()):
    return [{k: v for k, v in r.to_row().items() if k not in TIMING_COLUMNS | drop} for r in rows]


@pytest.mark.parametrize("backend", ["fast", "metaworld", "batched"])
def test_the_mean_action_is_the_policys_mean_and_repeats_its_episode_exactly(backend):
    spec = tiny_spec(episodes_per_task=2, env_backend=backend, max_episode_steps=40)
    theta = to_numpy(init_params(spec.policy_config(), spec.seed))
    request = rollout_request(spec, TaskRef("test", 3), theta, 0, Phase.FINAL_MEAN, 0)
    assert request.mean_action and request.episodes == 1
    twice = request.__class__(request.task, theta, request.seed, 2, mean_action=True)
    (batch,) = local_sampler(spec).sample([twice])
    # The env's reset and the action are both deterministic: one episode says it all.
    assert np.array_equal(batch.observations[0], batch.observations[1])
    assert np.array_equal(batch.rewards[0], batch.rewards[1])
    with torch.inference_mode():
        mean = action_mean(
            spec.policy_config(), from_numpy(theta), torch.from_numpy(batch.observations[0])
        )
    # The same forward, on another batch shape: equal to matmul rounding, no noise added.
    np.testing.assert_allclose(batch.actions[0], mean.numpy(), rtol=0, atol=1e-6)


def test_scoring_both_ways_leaves_every_sampled_column_and_training_as_they_were():
    sampled = list(run_in_process(tiny_spec(epochs=3, eval_every=2)))
    both = list(run_in_process(tiny_spec(epochs=3, eval_every=2, test_actions="both")))
    mean = list(run_in_process(tiny_spec(epochs=3, eval_every=2, test_actions="mean")))
    assert values(both, MEAN_COLUMNS) == values(sampled, MEAN_COLUMNS)
    tested = [1, 2]  # epoch 1 by the period, epoch 2 the last
    for rows in (both, mean):
        scores = [r.test_success_mean_action for r in rows]
        assert [e for e, s in enumerate(scores) if s is not None] == tested
    assert [r.test_success_mean_action for r in mean] == [r.test_success_mean_action for r in both]
    assert all(r.test_success is None and r.test_return is None for r in mean)
    # Training never sees the meta-tests: the mean-only run trains as the others do.
    train = {"train_success_post", "train_return_post", "mean_kl", "meta_loss", "policy_std"}
    assert [{k: r.to_row()[k] for k in train} for r in mean] == [
        {k: r.to_row()[k] for k in train} for r in sampled
    ]
    for rows in (sampled, both, mean):  # the final meta-test always both ways
        assert rows[-1].final_test_success is not None
        assert rows[-1].final_test_return_mean_action is not None
        assert rows[0].final_test_success_mean_action is None
    assert all(r.test_success_mean_action is None for r in sampled)
    stds = [r.policy_std for r in sampled]
    assert all(s > 0 for s in stds) and len(set(stds)) == len(stds)  # moved by every update


def test_a_bad_test_actions_is_refused_naming_the_field():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="test_actions"):
        tiny_spec(test_actions="greedy")
