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


# Each env backend besides SPEC's replays maml's golden run on its own path, recorded as
# "maml@<backend>": the batched path is a second definition of its tasks, so its bits are
# pinned as well. It was added in 0.3.0, so earlier records lack it; where this platform's
# record has no such run, it is reported as not recorded, not as a difference.
BACKEND_RUNS = {"maml@batched": "batched"}


def golden_runs() -> tuple[str, ...]:
    """The names of the golden runs: each paper algorithm's, then each backend run."""
    return (*ALGORITHMS, *BACKEND_RUNS)


def records() -> dict[str, Rows]:
    """Every recorded platform's rows, by platform."""
    recorded: dict[str, Rows] = json.loads(RECORDED.read_text())
    return recorded


def recorded() -> Rows | None:
    """The rows this machine must reproduce: its platform's, else the unnamed record's."""
    platforms = records()
    return platforms.get(numeric_platform(), platforms.get(UNNAMED))


def golden_spec(run: str) -> ExperimentSpec:
    """The spec of a golden run: SPEC with the run's algorithm, or maml on a run's backend."""
    if run in BACKEND_RUNS:
        return ExperimentSpec.model_validate(
            {**SPEC, "algorithm": "maml", "env_backend": BACKEND_RUNS[run]}
        )
    return ExperimentSpec.model_validate({**SPEC, "algorithm": run})


def golden_rows(run: str, columns: list[str]) -> list[dict[str, Any]]:
    """This machine's rows of a golden run, restricted to `columns`."""
    rows = run_in_process(golden_spec(run))
    return [{k: v for k, v in r.to_row().items() if k in columns} for r in rows]


def first_difference(run: str) -> str | None:
    """None where this machine reproduces the recorded rows exactly; else where it first
    departs (epoch, column, recorded value, value here), or that nothing is recorded."""
    rows = recorded()
    if rows is None or run not in rows:
        return f"no golden run {run} recorded for this platform ({numeric_platform()})"
    expected = rows[run]
    got = golden_rows(run, list(expected[0]))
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
    platforms[numeric_platform()] = {run: golden_rows(run, columns) for run in golden_runs()}
    RECORDED.write_text(json.dumps(platforms, indent=1) + "\n")


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python -m core.golden --record   (this platform's rows, into the file)")
    record()
