"""benchmarks/paper_budget.py: nothing written while a run of the plan is missing; with every
run recorded, each statistic PLAN.md fixed, computed from the runs' rows.

The first test's runs are written by it with known values (the summary is a pure function
of recorded rows). The second reads the suite's own recorded runs: the committed SUMMARY.md is
what they give."""

import shutil
import subprocess
import sys

import pytest

from core.run.metrics import CSV_COLUMNS, write_csv
from tests.conftest import ROOT

pytestmark = pytest.mark.subprocess

STEPS_AN_EPOCH = {"pick-place-v3-600": 100_000, "push-v3-1200": 100_000, "ml10-1.5e7": 200_000}


def rows(epochs: int, steps: int, top: float, final: float, **extra) -> list[dict]:
    """A run whose meta-test every 20 epochs climbs linearly to `top` at the last one, and
    whose train success climbs to top + 0.1, 0.05 above its success before adaptation."""
    tests = [e for e in range(epochs) if e % 20 == 19 or e == epochs - 1]
    out = []
    for epoch in range(epochs):
        row = dict.fromkeys(CSV_COLUMNS)
        row.update(
            epoch=epoch,
            env_steps=(epoch + 1) * steps,
            train_success_post=(top + 0.1) * (epoch + 1) / epochs,
            train_success_pre=(top + 0.1) * (epoch + 1) / epochs - 0.05,
            train_return_pre=1.0,
            train_return_post=3.0,
            epoch_seconds=10.0,
            **extra,
        )
        if epoch in tests:
            row["test_success"] = top * (tests.index(epoch) + 1) / len(tests)
        out.append(row)
    out[-1]["final_test_success"] = final
    return out


def record(results, study: str, name: str, run_rows: list[dict]) -> None:
    runs = results / "paper-budget" / study / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    with (runs / f"{name}.csv").open("w", newline="") as f:
        write_csv(run_rows, f)


def summary(results) -> subprocess.CompletedProcess:
    command = [sys.executable, "benchmarks/paper_budget.py", "--results", str(results)]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_summary_waits_for_every_run_then_gives_the_plans_statistics(tmp_path):
    pick = STEPS_AN_EPOCH["pick-place-v3-600"]
    record(tmp_path, "pick-place-v3-600", "maml-s0", rows(600, pick, 0.6, 0.40))
    record(tmp_path, "pick-place-v3-600", "maml-s1", rows(600, pick, 0.5, 0.30))
    weights = {"relative_weights": [0.99, 1.01] * 5, "spsa_weights": [0.5] * 10}
    delta = rows(600, pick, 0.3, 0.20, **weights)
    delta[-1]["test_success"] = 0.36  # its maximum at the last meta-test
    record(tmp_path, "pick-place-v3-600", "paper-delta-s0", delta)
    record(tmp_path, "push-v3-1200", "maml-s0", rows(1200, pick, 0.8, 0.70))
    ml10 = STEPS_AN_EPOCH["ml10-1.5e7"]
    for seed, top in enumerate((0.2, 0.3)):
        by_class = [0.1 * seed, 0.2, 0.3, 0.4, 0.5]
        run = rows(75, ml10, top, top / 2, final_test_success_by_class=by_class)
        record(tmp_path, "ml10-1.5e7", f"maml-s{seed}", run)

    waiting = summary(tmp_path)
    assert waiting.returncode != 0
    assert "1 runs of the plan are not recorded" in waiting.stderr
    assert "paper-budget/ml10-1.5e7/maml-s2" in waiting.stderr
    assert not (tmp_path / "paper-budget" / "SUMMARY.md").exists()

    by_class = [0.4, 0.2, 0.3, 0.4, 0.5]
    run = rows(75, ml10, 0.4, 0.2, final_test_success_by_class=by_class)
    record(tmp_path, "ml10-1.5e7", "maml-s2", run)
    done = summary(tmp_path)
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "paper-budget" / "SUMMARY.md").read_text()
    # Table I: maml's maxima over its two seeds (0.6, 0.5), its final scores (0.4, 0.3).
    assert "| pick-place-v3 | maml | 0.650 ± 0.071 (n=2) | 0.550 ± 0.071 (n=2) | 30, 30 |" in text
    assert "0.350 ± 0.071 (n=2) |" in text
    # Against the paper's pick-place levels: 0.55 vs 0.57 is within 0.10, 0.36 vs 0.60 not.
    assert "| maml | 0.550 ± 0.071 (n=2) | 0.57 |" in text and "matches (-0.02)" in text
    assert "misses (-0.24)" in text
    # The pair on seed 0: differences beside the paper's gains in points, the weights' range.
    assert "| max test | 0.600 | 0.360 | -0.240 | +0.03 |" in text
    assert "ranged over [0.9900, 1.0100]" in text
    # Time to 0.5: maml seed 0 climbs 0.02 a meta-test, reaching 0.5 at its 25th (epoch
    # 499); SPSA-Delta never does. The shared threshold is 0.9 x min(0.6, 0.36) = 0.324,
    # reached at maml's 17th meta-test (epoch 339) and SPSA-Delta's last (epoch 599).
    assert "| 0.500 | 5e+07 steps, 5000 s | never | - | - |" in text
    assert "| 0.324 | 3.4e+07 steps, 3400 s | 6e+07 steps, 6000 s | 1.76 | 1.76 |" in text
    # ML10: the maxima (0.2, 0.3, 0.4) over the three seeds, beside Meta-World's 31.6 %.
    assert "| max test | 0.200 | 0.300 | 0.400 | 0.300 ± 0.100 (n=3) |" in text
    # Each seed against each published maximum, without a tolerance: 0.2, 0.3 below 0.316.
    assert "| 2 of 3 below (-0.12, -0.02, +0.08) |" in text
    assert (
        "| Meta-World RL2 | 3 of 3 below (" in text and "matches (" not in text.split("## ML10")[1]
    )
    # Per held-out class: the first class's (0.0, 0.1, 0.4).
    assert "| 0.167 ± 0.208 (n=3) | 0.200 ± 0.000 (n=3) |" in text
    # The adaptation gain of every run: 0.05 in success, 2 in return, on every epoch.
    assert text.count("| +0.050 [+0.050, +0.050] | +2.0 [+2.0, +2.0] |") == 7
    curves = (tmp_path / "paper-budget" / "curves.svg").read_text()
    assert "paper maml test 0.57" in curves


def test_the_committed_summary_is_what_the_recorded_runs_give(tmp_path):
    """Anyone can recompute results/paper-budget/SUMMARY.md from the runs beside it: only
    the line naming the commit it was written at may differ."""
    committed = ROOT / "results" / "paper-budget"
    shutil.copytree(committed, tmp_path / "paper-budget")
    (tmp_path / "paper-budget" / "SUMMARY.md").unlink()
    done = summary(tmp_path)
    assert done.returncode == 0, done.stderr

    def without_commit(text: str) -> list[str]:
        return [line for line in text.splitlines() if "at commit" not in line]

    written = (tmp_path / "paper-budget" / "SUMMARY.md").read_text()
    assert without_commit(written) == without_commit((committed / "SUMMARY.md").read_text())
    assert "| pick-place-v3 | maml |" in written
