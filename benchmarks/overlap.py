"""Experiments queued together against one after the other: the worker pool's CPU sharing.

    python benchmarks/overlap.py --task pick-place-v3 --runs 2 --epochs 4

Each round queues the same runs (seeds 0..runs-1 of the task's default spec, `--epochs`
epochs, no meta-test) on a fresh SQLite database and drains them with a real worker pool on
a local Ray of all cores, in two modes, the order alternating between rounds:

  alone     `max_running: 1`, `experiments_per_cpu: 1`: one experiment after the other,
            its rollout actors a CPU each (the default's behaviour on one node);
  together  `max_running: auto`, `experiments_per_cpu: 2`: on a 2-core machine two
            experiments at once on the same CPUs, each phase taking what the other leaves.

It prints each mode's wall time (the first claim to the last finish, from the database),
their ratio, each mode's training env steps per second against P (MuJoCo alone, one process
per core, summed: `benchmarks/throughput.py --physics`'s column, measured in the same
round), where each run's time went (its epochs' sampling and update seconds, summed), and
fails if any metric row differs between the modes in a column other than the timings.
`--modes alone` (or `together`) times one mode only.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from sqlalchemy import select  # noqa: E402

from core.run.metrics import CSV_COLUMNS, TIMING_COLUMNS  # noqa: E402
from core.specs.model import ExperimentSpec  # noqa: E402
from service.execution.pool import WorkerPool  # noqa: E402
from service.settings import Settings  # noqa: E402
from service.storage import results, submissions  # noqa: E402
from service.storage.db import make_engine, make_sessionmaker, upgrade_to_head  # noqa: E402
from service.storage.models import Experiment  # noqa: E402

MODES: dict[str, dict[str, Any]] = {
    "alone": {"max_running": 1, "experiments_per_cpu": 1},
    "together": {"max_running": "auto", "experiments_per_cpu": 2},
}


def drain(specs: list[ExperimentSpec], mode: str) -> tuple[float, list[list[dict[str, Any]]]]:
    """Queue `specs`, run them all with a pool in `mode`; (wall seconds, each run's rows)."""
    with tempfile.TemporaryDirectory() as folder:
        url = f"sqlite:///{Path(folder) / 'metarl.sqlite'}"
        upgrade_to_head(url)
        sessions = make_sessionmaker(make_engine(url))
        with sessions() as session:
            ids = [submissions.new_experiment(session, spec).id for spec in specs]
            session.commit()
        settings = Settings(data_dir=Path(folder), poll_seconds=0.2, **MODES[mode])
        pool = WorkerPool(settings, sessions, worker_id=f"bench-{mode}")
        pool.start()
        try:
            while True:
                with sessions() as session:
                    statuses = session.scalars(select(Experiment.status)).all()
                if "failed" in statuses:
                    raise SystemExit(f"an experiment failed in mode {mode}")
                if all(s == "succeeded" for s in statuses):
                    break
                time.sleep(1.0)
        finally:
            pool.stop()
        with sessions() as session:
            runs = [session.get(Experiment, i) for i in ids]
            wall = max(r.finished_at for r in runs) - min(r.started_at for r in runs)
            stored = [results.metric_rows(session, i) for i in ids]
            rows = [[{c: getattr(r, c) for c in CSV_COLUMNS} for r in run] for run in stored]
    return wall.total_seconds(), rows


def without_timings(rows: list[list[dict[str, Any]]]) -> list[list[dict[str, Any]]]:
    return [[{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in run] for run in rows]


def phases(rows: list[list[dict[str, Any]]]) -> str:
    """Where each run's time went, summed over its epochs: sampling, the update, the rest."""

    def total(run: list[dict[str, Any]], column: str) -> float:
        return sum(r[column] or 0.0 for r in run)

    return ", ".join(
        f"run {i}: epochs {total(run, 'epoch_seconds'):.0f} s (sampling "
        f"{total(run, 'sample_seconds'):.0f}, update {total(run, 'learn_seconds'):.0f})"
        for i, run in enumerate(rows)
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", default="pick-place-v3")
    p.add_argument("--runs", type=int, default=2)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--physics-steps", type=int, default=20_000, help="per process, per round")
    p.add_argument("--modes", nargs="+", choices=list(MODES), default=list(MODES))
    args = p.parse_args()
    # Only now: benchmarks/throughput.py loads torch, which must come after `core`'s pins.
    from throughput import limit

    fields = {"epochs": args.epochs, "eval_every": 0, "final_test_tasks": 0}
    specs = [ExperimentSpec(task=args.task, seed=s, **fields) for s in range(args.runs)]
    cores = len(os.sched_getaffinity(0))
    seconds: dict[str, list[float]] = {mode: [] for mode in MODES}
    ratios, rates = [], {mode: [] for mode in MODES}
    reference = None
    for round_ in range(args.rounds):
        physics = limit(args.task, args.physics_steps, cores, stepper="physics")
        order = args.modes if round_ % 2 == 0 else list(reversed(args.modes))
        for mode in order:
            wall, rows = drain(specs, mode)
            steps = sum(run[-1]["env_steps"] for run in rows)
            seconds[mode].append(wall)
            rates[mode].append(steps / wall / physics)
            numbers = without_timings(rows)
            reference = reference or numbers
            if numbers != reference:
                raise SystemExit(f"round {round_}: the metric rows of mode {mode} differ")
            print(
                f"round {round_} {mode:8s} {wall:8.1f} s  {steps / wall:7.0f} steps/s "
                f"= {steps / wall / physics:.3f} of P ({physics:.0f} steps/s); {phases(rows)}",
                flush=True,
            )
        if len(args.modes) == 2:
            ratios.append(seconds["alone"][-1] / seconds["together"][-1])
    print(
        f"\n{args.runs} runs of {args.task}, {args.epochs} epochs, {args.rounds} round(s); "
        "every metric row identical in both modes"
    )
    for mode in args.modes:
        print(
            f"{mode:8s} median {statistics.median(seconds[mode]):8.1f} s, "
            f"{statistics.median(rates[mode]):.3f} of P"
        )
    if ratios:
        print(f"alone / together: median {statistics.median(ratios):.2f}x ({ratios})")


if __name__ == "__main__":
    main()
