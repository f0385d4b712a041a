"""The golden run: a seconds-long run of each paper algorithm whose every number is recorded.

The numbers in golden_metrics.json were recorded again for 0.3.0, whose default curvature
(`gauss-newton`, J^T F J by hand, core/curvature.py) multiplies by the KL's Hessian, takes
the meta-gradient and values the line search's trial points with other rounding than
autograd did; the run uses the defaults, the fast env
path and that curvature, both named in SPEC.
They pin every invariant that keeps runs reproducible: the random streams and their salts
(core/streams.py), the learner's fixed thread count, episodes stepped as groups of K, the
baseline's solver, and the paper's equations. A change that moves any of them, or a
package version that computes differently, gives other numbers here. `tests/test_golden.py`
checks them in CI and `metarl doctor` on any machine; if a change is meant, record the file
again (`python -m core.golden --record`), say so in the commit and in CHANGELOG.md.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from core.experiment import run_in_process
from core.metrics import TIMING_COLUMNS
from core.spec import ALGORITHMS, ExperimentSpec

RECORDED = Path(__file__).with_name("golden_metrics.json")
SPEC: dict[str, Any] = dict(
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
    # The default backend and curvature, named so that a later default does not move the
    # numbers.
    env_backend="fast",
    curvature="gauss-newton",
)


def recorded() -> dict[str, list[dict[str, Any]]]:
    recorded: dict[str, list[dict[str, Any]]] = json.loads(RECORDED.read_text())
    return recorded


def golden_rows(algorithm: str, columns: list[str]) -> list[dict[str, Any]]:
    """This machine's rows of the golden run, restricted to `columns`."""
    rows = run_in_process(ExperimentSpec.model_validate({**SPEC, "algorithm": algorithm}))
    return [{k: v for k, v in r.to_row().items() if k in columns} for r in rows]


def first_difference(algorithm: str) -> str | None:
    """None where this machine reproduces the recorded rows exactly; else where it first
    departs (epoch, column, recorded value, value here)."""
    expected = recorded()[algorithm]
    got = golden_rows(algorithm, list(expected[0]))
    for epoch, (want, have) in enumerate(zip(expected, got, strict=True)):
        for column, value in want.items():
            if have[column] != value:
                return f"epoch {epoch} {column}: recorded {value!r}, here {have[column]!r}"
    return None


def record() -> None:
    columns = [c for c in recorded()["maml"][0] if c not in TIMING_COLUMNS]
    RECORDED.write_text(
        json.dumps({a: golden_rows(a, columns) for a in ALGORITHMS}, indent=1) + "\n"
    )


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python -m core.golden --record   (writes core/golden_metrics.json)")
    record()
