"""benchmarks/ml10_peer.py: nothing written until ours' three seeds and the peer's seed 1 are
recorded; then PLAN.md's statistics from the files, and its verdict by its own rule."""

import csv
import math
import statistics
import subprocess
import sys

import pytest

from core.run.metrics import CSV_COLUMNS, write_csv
from tests.conftest import ROOT

pytestmark = pytest.mark.subprocess

CLASSES = ["door-close-v3", "drawer-open-v3", "lever-pull-v3", "shelf-place-v3", "sweep-into-v3"]


def our_run(final: float) -> list[dict]:
    """100 epochs; a meta-test both ways every 5th; the inner step adds 0.05."""
    rows = []
    for epoch in range(100):
        row = dict.fromkeys(CSV_COLUMNS)
        tested = epoch % 5 == 4
        row.update(
            epoch=epoch,
            env_steps=(epoch + 1) * 200_000,
            train_success_pre=0.10,
            train_success_post=0.15,
            train_return_pre=100.0,
            train_return_post=110.0,
            epoch_seconds=100.0,
            policy_std=0.9,
            test_success=0.2 if tested else None,
            test_success_mean_action=(0.3 if epoch == 49 else 0.25) if tested else None,
        )
        rows.append(row)
    rows[-1].update(
        final_test_success=final - 0.05,
        final_test_success_mean_action=final,
        final_test_success_by_class_mean_action=[final] * 5,
    )
    return rows


def record_ours(results, seed: int, final: float) -> None:
    runs = results / "ml10-peer" / "ours" / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    with (runs / f"maml-s{seed}.csv").open("w", newline="") as f:
        write_csv(our_run(final), f)


def record_peer(results, seed: int, final: float | None) -> None:
    """Evaluations after iterations 5, 10, ..., 95 at 0.2 (0.4 at 50) and, given `final`,
    the final one; train lines with a gain of 0.02."""
    folder = results / "ml10-peer" / "peer" / f"s{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    iterations = list(range(5, 100, 5)) + ([100] if final is not None else [])
    with (folder / "evaluations.csv").open("w", newline="") as f:
        names = ["iteration", "global_step", "evaluator_success", "evaluator_return", "goals"]
        names += ["per_goal_success", "classes", "per_goal_success_by_class"]
        writer = csv.DictWriter(f, [*names, "evaluator_success_by_class"])
        writer.writeheader()
        for i in iterations:
            value = final if i == 100 else (0.4 if i == 50 else 0.2)
            writer.writerow(
                dict(
                    iteration=i,
                    global_step=i * 200_000,
                    evaluator_success=value + 0.1,
                    evaluator_return=1.0,
                    goals=200,
                    per_goal_success=value,
                    classes=";".join(CLASSES),
                    per_goal_success_by_class=";".join([repr(value)] * 5),
                    evaluator_success_by_class=";".join([repr(value + 0.1)] * 5),
                )
            )
    with (folder / "train.csv").open("w", newline="") as f:
        writer = csv.DictWriter(
            f, ["iteration", "inner_step", "episodes", "success", "mean_return"]
        )
        writer.writeheader()
        for i in range(100):
            for step, success in ((0, 0.1), (1, 0.12)):
                writer.writerow(
                    dict(
                        iteration=i,
                        inner_step=step,
                        episodes=200,
                        success=success,
                        mean_return=10.0,
                    )
                )


def summary(results) -> subprocess.CompletedProcess:
    command = [sys.executable, "benchmarks/ml10_peer.py", "--results", str(results)]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_summary_waits_then_gives_the_verdict_by_the_plans_rule(tmp_path):
    for seed, final in enumerate((0.20, 0.24, 0.28)):
        record_ours(tmp_path, seed, final)
    record_peer(tmp_path, 1, None)  # its final evaluation not yet run
    waiting = summary(tmp_path)
    assert waiting.returncode != 0 and "peer s1 (its final evaluation)" in waiting.stderr
    assert not (tmp_path / "ml10-peer" / "SUMMARY.md").exists()

    record_peer(tmp_path, 1, 0.10)
    done = summary(tmp_path)
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "ml10-peer" / "SUMMARY.md").read_text()
    # d = 0.24 - 0.10; s = our seeds' sd, 0.04 (above the binomial sd at p = 0.205, 0.029);
    # margin 2 x 0.04 x sqrt(1/3 + 1) = 0.092: ours is above the peer's range.
    margin = 2 * statistics.stdev([0.20, 0.24, 0.28]) * math.sqrt(1 / 3 + 1)
    assert f"d = +0.140, s = 0.040, margin 2 s sqrt(1/n_o + 1/n_p) = {margin:.3f}" in text
    assert "**Ours is above.**" in text
    assert (
        "| max over training, mean action | 0.300 | 0.300 | 0.300 | 0.300 ± 0.000 (n=3) |" in text
    )
    assert "| 0.400 | 0.400 ± - (n=1) |" in text  # the peer's maximum, at iteration 50
    assert "| ours s2 | 0.280 | 0.280 |" in text and "| peer s1 | 0.100 |" in text
    assert "| ours s0 | +0.050 [+0.050, +0.050] | +10.0 [+10.0, +10.0] | 0.900 |" in text
    assert "| peer s1 | +0.020 [+0.020, +0.020] |" in text

    record_peer(tmp_path, 1, 0.22)  # close to ours: within
    again = summary(tmp_path)
    assert again.returncode == 0, again.stderr
    assert (
        "**Ours is within the peer's range.**"
        in (tmp_path / "ml10-peer" / "SUMMARY.md").read_text()
    )
