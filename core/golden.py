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

The bits also depend on the CPU (core/machine.py), so the file holds one record per numeric
platform, keyed `vendor capability` (`AuthenticAMD AVX2`). `--record` writes this machine's
and keeps the others'; a change that moves the numbers on purpose records every platform
that CI runs on. The record made before platforms were named (`UNNAMED`, on a machine whose
CPU was not written down; not an AMD AVX2 one, whose numbers differ) is what a platform
without a record of its own is compared with, as every machine was then.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from core.experiment import run_in_process
from core.machine import numeric_platform
from core.metrics import TIMING_COLUMNS
from core.spec import ALGORITHMS, ExperimentSpec

Rows = dict[str, list[dict[str, Any]]]  # the golden run's rows, by algorithm
RECORDED = Path(__file__).with_name("golden_metrics.json")
UNNAMED = "platform not recorded"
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


def records() -> dict[str, Rows]:
    """Every recorded platform's rows, by platform."""
    recorded: dict[str, Rows] = json.loads(RECORDED.read_text())
    return recorded


def recorded() -> Rows | None:
    """The rows this machine must reproduce: its platform's, else the unnamed record's."""
    platforms = records()
    return platforms.get(numeric_platform(), platforms.get(UNNAMED))


def golden_rows(algorithm: str, columns: list[str]) -> list[dict[str, Any]]:
    """This machine's rows of the golden run, restricted to `columns`."""
    rows = run_in_process(ExperimentSpec.model_validate({**SPEC, "algorithm": algorithm}))
    return [{k: v for k, v in r.to_row().items() if k in columns} for r in rows]


def first_difference(algorithm: str) -> str | None:
    """None where this machine reproduces the recorded rows exactly; else where it first
    departs (epoch, column, recorded value, value here), or that nothing is recorded."""
    rows = recorded()
    if rows is None:
        return f"no golden run recorded for this platform ({numeric_platform()})"
    expected = rows[algorithm]
    got = golden_rows(algorithm, list(expected[0]))
    for epoch, (want, have) in enumerate(zip(expected, got, strict=True)):
        for column, value in want.items():
            if have[column] != value:
                return f"epoch {epoch} {column}: recorded {value!r}, here {have[column]!r}"
    return None


def record() -> None:
    """This platform's rows, written beside the other platforms' (the columns as recorded)."""
    platforms = records()
    some = next(iter(platforms.values()))
    columns = [c for c in some["maml"][0] if c not in TIMING_COLUMNS]
    platforms[numeric_platform()] = {a: golden_rows(a, columns) for a in ALGORITHMS}
    RECORDED.write_text(json.dumps(platforms, indent=1) + "\n")


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python -m core.golden --record   (this platform's rows, into the file)")
    record()
