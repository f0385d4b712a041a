"""The golden run: a seconds-long run of each paper algorithm whose every number is recorded.

The run uses the spec's defaults with the fast env path and the `gauss-newton` curvature,
both named in SPEC. Its numbers pin every invariant that keeps runs reproducible: the random
streams and their salts (core/streams.py), the learner's fixed thread count, episodes
stepped as groups of K, the baseline's solver, and the paper's equations. A change that
moves any of them, or a package version that computes differently, gives other numbers
here. `tests/run/test_golden.py` checks them in CI and `metarl doctor` on any machine; if a
change is meant, record the file again (`python -m core.run.golden --record`), say so in
the commit and in CHANGELOG.md, which says when each record was made.

The bits also depend on the CPU (core/machine.py), so the file holds one record per numeric
platform, keyed `vendor capability [pinned]` (`AuthenticAMD AVX2 pinned`: the numeric pins
of core/__init__.py hold, as they do in every process of ours on a CPU with AVX2; a key
without `pinned` is compared with a process whose caller unset them). `--record` writes this
machine's and keeps the others'; a change that moves the numbers on purpose records every
platform that CI runs on. `UNNAMED`, on a CPU that was not written down (not an AMD AVX2
one, whose numbers differ), is what a platform without a record of its own is compared with.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from core.machine import numeric_platform
from core.run.experiment import run_in_process
from core.run.metrics import TIMING_COLUMNS
from core.specs.model import ALGORITHMS, ExperimentSpec
from core.specs.presets import TINY_FIELDS

Rows = dict[str, list[dict[str, Any]]]  # the golden run's rows, by algorithm
RECORDED = Path(__file__).with_name("golden_metrics.json")
UNNAMED = "platform not recorded"
SPEC: dict[str, Any] = dict(
    task="reach-v3",
    **{**TINY_FIELDS, "epochs": 3, "max_episode_steps": 50, "final_test_tasks": 0},
    weighting={"warmup_epochs": 0, "alpha": 5.0, "beta": 0.05, "min_weight": 0.01},
    # The default backend and curvature, named so that a later default does not move the
    # numbers.
    env_backend="fast",
    curvature="gauss-newton",
)


# The variant runs: every code path besides the three algorithms' whose bits
# may depend on the CPU, each named and recorded like them. Each env backend besides SPEC's
# replays maml (the batched path is a second definition of its tasks), the exact curvature
# does, and each weighting kind and update runs under maml-spsa-delta with weights by task
# (the direct weightings are the ones whose arithmetic once took another path with the CPU's
# vector width). Records made before a variant existed lack it; where this platform's record
# has no such run, it is reported as not recorded, not as a difference.
BY_TASK = {"by": "task", "signal": "return-gap", "warmup_epochs": 0}


def _by_task(**weighting: Any) -> dict[str, Any]:
    """maml-spsa-delta with weights by task, fed by the return gap, of the given kind."""
    return {"algorithm": "maml-spsa-delta", "weighting": {**BY_TASK, **weighting}}


VARIANT_RUNS: dict[str, dict[str, Any]] = {
    "maml@batched": {"env_backend": "batched"},
    "maml@metaworld": {"env_backend": "metaworld"},
    "maml@exact": {"curvature": "exact"},
    "uncertainty-spsa": _by_task(kind="uncertainty"),
    "tilted-gradient": _by_task(kind="tilted", update="gradient"),
    "tilted-direct": _by_task(
        kind="tilted", update="direct", signal="failure-rate", temperature=0.25
    ),
    "uncertainty-direct": _by_task(kind="uncertainty", update="direct", floor=0.01),
}


def golden_runs() -> tuple[str, ...]:
    """The names of the golden runs: each paper algorithm's, then each variant."""
    return (*ALGORITHMS, *VARIANT_RUNS)


def records() -> dict[str, Rows]:
    """Every recorded platform's rows, by platform."""
    recorded: dict[str, Rows] = json.loads(RECORDED.read_text())
    return recorded


def recorded() -> Rows | None:
    """The rows this machine must reproduce: its platform's, else the unnamed record's."""
    platforms = records()
    return platforms.get(numeric_platform(), platforms.get(UNNAMED))


def golden_spec(run: str) -> ExperimentSpec:
    """The spec of a golden run: SPEC with the run's algorithm, or with a variant's fields."""
    if run in VARIANT_RUNS:
        return ExperimentSpec.model_validate({**SPEC, "algorithm": "maml", **VARIANT_RUNS[run]})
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
        sys.exit(
            "usage: python -m core.run.golden --record   (this platform's rows, into the file)"
        )
    record()
