"""Cheaper meta-tests (`test_episodes`, `final_test_episodes`): fewer episodes after
adapting, training untouched."""

import pytest
from pydantic import ValidationError

from core.algo.policy import init_params, to_numpy
from core.algo.sampling import Phase
from core.envs.tasks import TaskRef
from core.run.experiment import local_sampler, rollout_request, run_in_process
from core.run.metrics import TIMING_COLUMNS
from tests.core.conftest import tiny_spec

TEST_COLUMNS = {"test_success", "test_return", "final_test_success", "final_test_return"}


def values(rows):
    return [{k: v for k, v in r.to_row().items() if k not in TIMING_COLUMNS} for r in rows]


def test_only_the_meta_tests_episodes_after_adapting_are_fewer():
    spec = tiny_spec(episodes_per_task=3, test_episodes=1, final_test_episodes=2)
    theta = to_numpy(init_params(spec.policy_config(), spec.seed))
    task = TaskRef("test", 0)
    sampler = local_sampler(spec)
    for phase in Phase:
        request = rollout_request(spec, task, theta, 0, phase, 0)
        (batch,) = sampler.sample([request])
        # The mean-action phases: one episode (the env and the policy are deterministic).
        expected = {Phase.TEST_POST: 1, Phase.FINAL_POST: 2, Phase.TEST_MEAN: 1}.get(phase, 3)
        expected = 1 if phase == Phase.FINAL_MEAN else expected
        assert batch.n_episodes == expected, phase


def test_a_run_with_fewer_test_episodes_trains_the_same_and_scores_on_fewer():
    full = values(run_in_process(tiny_spec(episodes_per_task=3)))
    all_k = run_in_process(tiny_spec(episodes_per_task=3, test_episodes=3, final_test_episodes=3))
    short = values(run_in_process(tiny_spec(episodes_per_task=3, test_episodes=1)))
    assert values(all_k) == full  # K episodes is today's meta-test, bit for bit
    for row, reference in zip(short, full, strict=True):
        assert {k: v for k, v in row.items() if k not in TEST_COLUMNS} == {
            k: v for k, v in reference.items() if k not in TEST_COLUMNS
        }
    assert [r["test_return"] for r in short] != [r["test_return"] for r in full]
    assert short[-1]["final_test_return"] == full[-1]["final_test_return"]  # the final: K


def test_more_test_episodes_than_k_grow_the_envs_and_leave_training_alone():
    more = values(run_in_process(tiny_spec(episodes_per_task=2, final_test_episodes=5)))
    full = values(run_in_process(tiny_spec(episodes_per_task=2)))
    for row, reference in zip(more, full, strict=True):
        assert {k: v for k, v in row.items() if k not in TEST_COLUMNS} == {
            k: v for k, v in reference.items() if k not in TEST_COLUMNS
        }
    spec = tiny_spec(episodes_per_task=2, test_episodes=5)
    theta = to_numpy(init_params(spec.policy_config(), spec.seed))
    request = rollout_request(spec, TaskRef("test", 0), theta, 0, Phase.TEST_POST, 0)
    assert local_sampler(spec).sample([request])[0].n_episodes == 5


@pytest.mark.parametrize("field", ["test_episodes", "final_test_episodes"])
@pytest.mark.parametrize("value", [0, 51, "3"])
def test_a_bad_count_is_refused_naming_the_field(field, value):
    with pytest.raises(ValidationError, match=field):
        tiny_spec(**{field: value})
