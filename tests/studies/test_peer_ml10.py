"""benchmarks/peer_ml10.py reads the peer's logs: every goal once per evaluation, per class;
a resume's repeated iterations replace the first ones; an evaluation cut off is dropped."""

import json
import sys

import pytest

from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))


def evaluation_lines(iteration: int, success: float, complete: bool = True) -> list[str]:
    """An evaluation after `iteration`: 10 batches of 20 envs, 4 goals of each of 5 classes;
    class c's goals succeed with `success` * c (the evaluator reports 1 for every class)."""
    from peer_ml10 import EVALS_PER_EVALUATION

    names = [f"class-{env % 5}" for env in range(20)]
    lines = [f"Iteration {iteration}, Global num of steps {iteration * 200_000}"]
    for _ in range(EVALS_PER_EVALUATION if complete else 3):
        goals = {
            "task_names": names,
            "per_goal_success": [success * (env % 5) for env in range(20)],
            "evaluator_success_by_class": {f"class-{c}": 1.0 for c in range(5)},
        }
        lines.append("METARL_PER_GOAL " + json.dumps(goals))
    if complete:
        lines.append("Mean evaluation success rate: 1.0000 return: 123.0000")
    return lines


def train_line(iteration: int, step: int, success: float) -> str:
    row = {"iteration": iteration, "inner_step": step, "episodes": 200, "success": success}
    return "METARL_TRAIN " + json.dumps({**row, "mean_return": 10.0 * success})


def test_the_logs_give_each_evaluation_per_goal_and_the_last_word_on_each_iteration(tmp_path):
    from peer_ml10 import parse_logs

    first = [
        train_line(4, 0, 0.1),
        train_line(4, 1, 0.2),
        *evaluation_lines(5, 0.1),
        train_line(6, 0, 0.3),
        *evaluation_lines(10, 0.2, complete=False),  # cut off: the machine went away
    ]
    final = evaluation_lines(99, 0.25)[1:-1]  # the final evaluation, after the last iteration
    resumed = [train_line(6, 0, 0.35), *evaluation_lines(10, 0.2), "METARL_FINAL_START", *final]
    resumed.append("METARL_FINAL success 0.9 return 100.0")
    logs = []
    for i, lines in enumerate((first, resumed)):
        logs.append(tmp_path / f"{i:03d}.txt")
        logs[-1].write_text("\n".join(["some other output", *lines, ""]))
    train, evaluations = parse_logs(logs)
    assert train[(6, 0)]["success"] == 0.35 and train[(4, 1)]["success"] == 0.2
    assert sorted(evaluations) == [5, 10, 100]
    assert evaluations[100]["global_step"] == 20_000_000
    assert evaluations[100]["evaluator_success"] == 0.9
    assert evaluations[100]["per_goal_success"] == pytest.approx(0.5)
    five = evaluations[5]
    assert five["goals"] == 200 and five["global_step"] == 1_000_000
    assert five["per_goal_success"] == pytest.approx(0.1 * 2)  # the mean of 0, .1, .2, .3, .4
    assert five["classes"] == ";".join(f"class-{c}" for c in range(5))
    by_class = [float(v) for v in five["per_goal_success_by_class"].split(";")]
    assert by_class == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert five["evaluator_success"] == 1.0 and five["evaluator_success_by_class"].count("1.0") == 5
    assert evaluations[10]["per_goal_success"] == pytest.approx(0.4)
