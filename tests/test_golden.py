"""Golden metrics: a seconds-long run of each paper algorithm must give these numbers.

They were recorded before the weighting options were added and pin every invariant that
keeps runs reproducible: the random streams and their salts (core/streams.py), the learner's
fixed thread count, episodes stepped as groups of K, the baseline's solver, and the paper's
equations. A change that moves any of them fails here; if the change is meant, record the
file again (`python tests/test_golden.py`) and say so in the commit.
"""

import json
import sys
from pathlib import Path

import pytest

from core.experiment import run_in_process
from core.metrics import TIMING_COLUMNS
from core.spec import ExperimentSpec

GOLDEN = Path(__file__).with_name("golden_metrics.json")
SPEC = dict(
    task="reach-v3",
    epochs=3,
    meta_batch_size=2,
    episodes_per_task=1,
    max_episode_steps=50,
    eval_every=1,
    n_test_tasks=2,
    final_test_tasks=0,
    hidden_sizes=[16],
    spsa_warmup_epochs=0,
    spsa_alpha=5.0,
    spsa_beta=0.05,
    spsa_min_weight=0.01,
)


def golden_rows(algorithm: str, columns: list[str]) -> list[dict]:
    rows = run_in_process(ExperimentSpec(**SPEC, algorithm=algorithm))
    return [{k: v for k, v in r.to_row().items() if k in columns} for r in rows]


@pytest.mark.parametrize("algorithm", ["maml", "maml-spsa-delta", "maml-spsa-track"])
def test_the_golden_metrics_hold(algorithm):
    expected = json.loads(GOLDEN.read_text())[algorithm]
    got = golden_rows(algorithm, list(expected[0]))
    assert got == expected


if __name__ == "__main__":
    columns = [c for c in json.loads(GOLDEN.read_text())["maml"][0] if c not in TIMING_COLUMNS]
    record = {a: golden_rows(a, columns) for a in ("maml", "maml-spsa-delta", "maml-spsa-track")}
    GOLDEN.write_text(json.dumps(record, indent=1) + "\n")
    sys.exit(0)
