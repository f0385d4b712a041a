"""`metarl run` as a real process: a tiny run end to end, and bad input refused with a message."""

import csv

import pytest

from core.run.metrics import CSV_COLUMNS
from tests.system.conftest import metarl, tiny_flags


# Delta and Track share every code path but the reference loss; the in-process tests cover both.
@pytest.mark.parametrize("algorithm", ["maml", "maml-spsa-track"])
def test_metarl_run_end_to_end(tmp_path, algorithm):
    out = tmp_path / algorithm
    result = metarl(
        "run",
        *tiny_flags(max_steps=50, eval_every=1),
        "--algorithm",
        algorithm,
        "--set",
        "n_test_tasks=2",
        "--set",
        "weighting.warmup_epochs=0",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("epoch ") == 2
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [0, 1]
    # The lines number the epochs as the CSV does, and the last gives the final meta-test.
    assert "epoch    0 of 0-1" in result.stdout and "epoch    1 of 0-1" in result.stdout
    final = float(rows[-1]["final_test_success"])
    assert f"final meta-test: success {final:.3f} (sampled actions)" in result.stdout
    assert tuple(rows[0]) == CSV_COLUMNS
    assert [int(r["env_steps"]) for r in rows] == [200, 400]
    for r in rows:
        for key in ("train_success_pre", "train_success_post", "test_success"):
            assert 0.0 <= float(r[key]) <= 1.0
        assert (r["spsa_weights"] == "") == (algorithm == "maml")
    assert list(out.glob("events.out.tfevents.*"))


def test_metarl_run_rejects_bad_input_with_a_message(tmp_path):
    result = metarl("run", "--task", "nope-v3", "--epochs", "0", "--out", str(tmp_path / "x"))
    assert result.returncode == 2
    assert "unknown task 'nope-v3'" in result.stderr and "epochs" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "x").exists()
