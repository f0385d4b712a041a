"""ML10 and ML45: the meta-batch over the train classes, the meta-test over the held-out
classes, and a task-set spec's settings and refusals."""

import pytest
from pydantic import ValidationError

from core.envs.tasks import (
    choose_test_tasks,
    class_index,
    sample_train_tasks,
    set_classes,
)
from core.specs.model import ExperimentSpec
from core.specs.presets import MAX_EPOCHS


@pytest.mark.parametrize("task_set", ["ML10", "ML45"])
def test_each_epoch_draws_every_train_class_and_distinct_goals(task_set):
    classes = len(set_classes(task_set, "train"))
    for epoch in range(5):
        refs = sample_train_tasks(task_set, 2 * classes if classes == 10 else classes, 3, epoch)
        assert len(set(refs)) == len(refs)  # no task twice
        counts = [0] * classes
        for ref in refs:
            counts[class_index(ref)] += 1
        assert set(counts) == {len(refs) // classes}  # every class equally often
        assert refs == sample_train_tasks(task_set, len(refs), 3, epoch)  # pure in (seed, epoch)
    first, second = (sample_train_tasks(task_set, classes, 3, epoch) for epoch in (0, 1))
    assert first != second


def test_a_meta_batch_smaller_than_the_set_takes_other_classes_each_epoch():
    seen = set()
    for epoch in range(4):
        refs = sample_train_tasks("ML10", 4, 0, epoch)
        classes = [class_index(r) for r in refs]
        assert len(set(classes)) == 4  # four distinct classes an epoch
        seen |= set(classes)
    assert len(seen) > 4


def test_meta_tests_spread_over_every_held_out_class():
    refs = choose_test_tasks("ML10", 12, seed=4)
    per_class = [sum(class_index(r) == c for r in refs) for c in range(5)]
    assert sorted(per_class) == [2, 2, 2, 3, 3] and {r.split for r in refs} == {"test"}
    assert choose_test_tasks("ML10", 12, seed=4) == refs


def test_a_task_set_spec_takes_meta_world_plus_settings_and_is_validated_at_the_field():
    ml10, ml45 = ExperimentSpec(task="ML10"), ExperimentSpec(task="ML45")
    assert (ml10.meta_batch_size, ml45.meta_batch_size) == (20, 45)
    # 2e6 env steps per train class: 10 x 2e6 / (20 x 2 x 10 x 500) epochs.
    assert ml10.epochs * ml10.env_steps_per_epoch == 10 * 2_000_000
    assert ml45.epochs * ml45.env_steps_per_epoch == 45 * 2_000_000
    # An epoch too small to spend that in MAX_EPOCHS gets the most epochs a spec allows.
    tiny = dict(task="ML10", meta_batch_size=1, episodes_per_task=1, max_episode_steps=1)
    assert ExperimentSpec(**tiny).epochs == MAX_EPOCHS
    assert ExperimentSpec(task="ML10", epochs=3, meta_batch_size=10).epochs == 3
    assert ExperimentSpec(task="ML10", env_backend="fast").env_backend == "fast"

    def error_of(**fields) -> tuple[tuple, str]:
        with pytest.raises(ValidationError) as caught:
            ExperimentSpec(**fields)
        (error,) = caught.value.errors()
        return error["loc"], error["msg"]

    loc, msg = error_of(task="reach-v3", algorithm="maml-spsa-delta", weighting={"by": "class"})
    assert loc == ("weighting",) and "task set" in msg
    loc, _ = error_of(task="ML20")
    assert loc == ("task",)
