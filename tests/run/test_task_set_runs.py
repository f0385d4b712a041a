"""ML10 and ML45 on real Meta-World envs: the benchmark's task order, a tiny ML10 run's
per-class success and bit-exact resume, and the per-class columns of a row."""

import csv
import io

import numpy as np
import pytest

from core.algo.sampling import EpisodeBatch
from core.envs.tasks import (
    GOALS_PER_CLASS,
    TASK_SETS,
    Benchmark,
    TaskRef,
    class_index,
    set_classes,
)
from core.run.experiment import local_sampler, run_epochs, run_in_process, success_by_class
from core.run.learner import MetaLearner
from core.run.metrics import CSV_COLUMNS, TIMING_COLUMNS, parse_csv_row, write_csv
from core.specs.model import ExperimentSpec
from core.specs.presets import TINY_FIELDS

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
