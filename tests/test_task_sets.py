"""ML10 and ML45: the meta-batch over the train classes, the meta-test on the held-out
classes, per-class success, weights by class, and resume, on real Meta-World envs."""

import csv
import io

import numpy as np
import pytest
from pydantic import ValidationError

from core.algo.sampling import EpisodeBatch
from core.envs.tasks import (
    GOALS_PER_CLASS,
    TASK_SETS,
    Benchmark,
    TaskRef,
    choose_test_tasks,
    class_index,
    sample_train_tasks,
    set_classes,
)
from core.run.experiment import local_sampler, run_epochs, run_in_process, success_by_class
from core.run.learner import MetaLearner
from core.run.metrics import CSV_COLUMNS, TIMING_COLUMNS, parse_csv_row, write_csv
from core.specs.model import ExperimentSpec
from core.specs.presets import MAX_EPOCHS
from tests.conftest import TINY_FIELDS

ML10_TINY = {
    **TINY_FIELDS,
    "task": "ML10",
    "meta_batch_size": 10,
    "max_episode_steps": 20,
    "n_test_tasks": 5,
    "final_test_tasks": 5,
}


def without(rows, columns):
    return [{k: v for k, v in r.to_row().items() if k not in columns} for r in rows]


@pytest.fixture(scope="module")
def ml10() -> Benchmark:
    return Benchmark(ExperimentSpec(task="ML10").env_config())


def test_the_benchmark_orders_tasks_by_class_and_holds_out_other_classes(ml10):
    for split in ("train", "test"):
        classes = set_classes("ML10", split)
        assert ml10.n_tasks(split) == GOALS_PER_CLASS * len(classes)
        for index in range(ml10.n_tasks(split)):
            ref = TaskRef(split, index)
            assert ml10.task(ref).env_name == classes[class_index(ref)]
    assert set(TASK_SETS["ML10"]["train"]).isdisjoint(TASK_SETS["ML10"]["test"])
    assert len(set_classes("ML45", "train")) == 45 and len(set_classes("ML45", "test")) == 5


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


def test_a_tiny_ml10_run_reports_success_by_class_and_resumes_bit_exact():
    spec = ExperimentSpec(
        **{
            **ML10_TINY,
            "epochs": 3,
            "algorithm": "maml-spsa-delta",
            "weighting": {"kind": "tilted", "by": "class", "warmup_epochs": 0},
            "test_actions": "both",
        }
    )
    assert spec.weighting_config().entries == 10
    straight = list(run_in_process(spec))
    for row in straight:
        assert len(row.train_success_by_class) == 10 and len(row.test_success_by_class) == 5
        assert len(row.test_success_by_class_mean_action) == 5
        assert len(row.spsa_weights) == 10  # one weight per train class
        assert row.test_success == pytest.approx(
            sum(row.test_success_by_class) / 5  # one held-out task of each class
        )
    assert straight[-1].final_test_success_by_class is not None
    assert len(straight[-1].final_test_success_by_class_mean_action) == 5
    assert straight[-1].spsa_weights != straight[0].spsa_weights

    learner = MetaLearner(spec)
    first = list(run_epochs(spec.model_copy(update={"epochs": 1}), local_sampler(spec), learner))
    resumed = MetaLearner(spec)
    resumed.load_state_dict(learner.state_dict())
    rest = list(run_epochs(spec, local_sampler(spec), resumed, start_epoch=1))
    final = {c for c in CSV_COLUMNS if c.startswith("final_test_")}
    assert without(straight[:1], TIMING_COLUMNS | final) == without(first, TIMING_COLUMNS | final)
    assert without(straight[1:], TIMING_COLUMNS) == without(rest, TIMING_COLUMNS)


def test_a_class_with_no_task_this_epoch_is_missing_in_the_row_and_in_its_csv():
    spec = ExperimentSpec(task="ML10", meta_batch_size=3)
    tasks = [TaskRef("test", 0), TaskRef("test", 1), TaskRef("test", 3 * GOALS_PER_CLASS)]
    steps = np.ones((1, 2, 39), np.float32), np.ones((1, 2, 4), np.float32), np.ones((1, 2))
    batches = [EpisodeBatch(*steps, np.array([success])) for success in (True, False, True)]
    by_class = success_by_class(spec, tasks, batches)
    assert by_class == (0.5, None, None, 1.0, None)
    out = io.StringIO()
    write_csv([{"test_success_by_class": list(by_class)}], out, ("test_success_by_class",))
    (row,) = csv.DictReader(io.StringIO(out.getvalue()))
    assert parse_csv_row(row)["test_success_by_class"] == list(by_class)


def test_ml1_rows_have_no_per_class_columns():
    (row,) = run_in_process(ExperimentSpec(**{**TINY_FIELDS, "task": "reach-v3", "epochs": 1}))
    assert row.train_success_by_class is None and row.test_success_by_class is None
