"""Chaos: a sweep of small experiments trains while an adversary keeps breaking the service.

    python benchmarks/chaos.py --experiments 4 --epochs 6 --faults 10 --seed 0

Loopback only. `metarl serve` (API + supervised worker process + local Ray) runs a sweep;
on a fixed random schedule (from --seed) the adversary kill -9s a rollout actor, the learner
actor, the worker process, the local Ray (GCS, raylet and actors), or the whole service
(which it then starts again on the same database), or SIGSTOPs the worker process past its
lease. At the end it checks, from the database, that every experiment succeeded, that every
epoch is stored exactly once, and that every run's metrics equal an uninterrupted in-process
run of the same spec, and prints the faults by kind, the recoveries, the time lost and the
rows lost or doubled. Exits 1 if any check fails.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx

from core.run.experiment import run_in_process
from core.run.metrics import CSV_COLUMNS, TIMING_COLUMNS
from core.specs.model import ExperimentSpec
from core.specs.presets import TINY_FIELDS
from service.cli.local import LocalService

KINDS = ("actor", "learner", "worker", "ray", "service", "freeze")
LEASE = 6.0


# Fast leases and heartbeats; a killed service costs its claims an attempt, and the sweep
# must outlive many; Ray's driver gives up on a lost GCS after 10 s instead of 60.
CHAOS_ENV = {
    "METARL_LEASE_SECONDS": str(LEASE),
    "METARL_HEARTBEAT_SECONDS": "1",
    "METARL_POLL_SECONDS": "0.2",
    "METARL_MAX_ATTEMPTS": "50",
    "METARL_RAY_NUM_CPUS": "2",
    "RAY_gcs_rpc_server_reconnect_timeout_s": "10",
}


def start_service(data_dir: Path) -> LocalService:
    return LocalService(data_dir, CHAOS_ENV).start()


def inject(kind: str, service: LocalService) -> tuple[bool, LocalService]:
    """One fault, and the service from then on (a new one after `service`). False if its
    target was not there (e.g. no actor between experiments)."""
    worker = service.worker_processes()
    if kind == "service":
        service.kill_all()
        return True, start_service(service.data_dir)
    if kind == "worker" and worker:
        os.kill(worker[0], signal.SIGKILL)
        return True, service
    if kind == "freeze" and worker:
        os.kill(worker[0], signal.SIGSTOP)
        time.sleep(LEASE + 2)  # past its lease: its writes must be refused or still owned
        os.kill(worker[0], signal.SIGCONT)
        return True, service
    commands = service.descendants()
    targets = {
        "actor": [pid for pid, cmd in commands if cmd.startswith("ray::RolloutActor")],
        "learner": [pid for pid, cmd in commands if cmd.startswith("ray::LearnerActor")],
        "ray": service.ray_processes(),
    }.get(kind, [])
    if not targets:
        return False, service
    for pid in targets if kind == "ray" else targets[:1]:
        with contextlib.suppress(ProcessLookupError):  # it may have died with the others
            os.kill(pid, signal.SIGKILL)
    return True, service


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--experiments", type=int, default=4)
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--faults", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="of the fault schedule")
    p.add_argument(
        "--every", type=float, nargs=2, default=(0.0, 4.0), help="delay after progress, s"
    )
    p.add_argument("--budget", type=float, default=1800, help="seconds for the whole sweep")
    args = p.parse_args()

    fields = dict(
        task="reach-v3",
        **TINY_FIELDS
        | {
            "epochs": args.epochs,
            "episodes_per_task": 2,
            "max_episode_steps": 100,
            "eval_every": 2,
        },
        weighting={"warmup_epochs": 1},
    )
    algorithms = ("maml", "maml-spsa-track")
    specs = [
        ExperimentSpec(**fields, algorithm=algorithms[i % 2], seed=i)
        for i in range(args.experiments)
    ]
    rng = random.Random(args.seed)
    data_dir = Path(tempfile.mkdtemp(prefix="chaos-"))
    service = start_service(data_dir)
    started = time.time()
    ids = [
        httpx.post(f"{service.url}/experiments", json=s.model_dump(mode="json"), timeout=30).json()[
            "id"
        ]
        for s in specs
    ]
    injected: Counter[str] = Counter()
    missed: Counter[str] = Counter()

    def progress() -> tuple[bool, bool, int]:
        """(all finished, one running, metric rows stored)."""
        with sqlite3.connect(data_dir / "metarl.sqlite") as db:
            statuses = [r[0] for r in db.execute("SELECT status FROM experiments")]
            rows = db.execute("SELECT count(*) FROM metrics").fetchone()[0]
        final = all(s in ("succeeded", "failed", "cancelled") for s in statuses)
        return final, "running" in statuses, rows

    rows_at_last_fault = 0
    try:
        while time.time() - started < args.budget:
            done, running, rows = progress()
            if done:
                break
            # Each fault lands in training, after at least one epoch was stored since the
            # last one: faults come again and again, but the sweep can still move.
            if sum(injected.values()) < args.faults and running and rows > rows_at_last_fault:
                time.sleep(rng.uniform(*args.every))
                kind = rng.choice(KINDS)
                hit, service = inject(kind, service)
                (injected if hit else missed)[kind] += 1
                rows_at_last_fault = progress()[2]
            else:
                time.sleep(0.5)
        wall = time.time() - started
    finally:
        with contextlib.suppress(subprocess.TimeoutExpired):  # stop() killed what was left
            service.stop()

    with sqlite3.connect(data_dir / "metarl.sqlite") as db:
        statuses = dict(db.execute("SELECT id, status FROM experiments"))
        counts = dict(
            db.execute("SELECT experiment_id, count(*) FROM metrics GROUP BY experiment_id")
        )
        distinct = dict(
            db.execute(
                "SELECT experiment_id, count(DISTINCT epoch) FROM metrics GROUP BY experiment_id"
            )
        )
        reasons = [r[0] for r in db.execute("SELECT reason FROM status_events")]
        epoch_seconds = db.execute("SELECT sum(epoch_seconds) FROM metrics").fetchone()[0] or 0
    lost = sum(args.epochs - distinct.get(i, 0) for i in ids)
    doubled = sum(counts.get(i, 0) - distinct.get(i, 0) for i in ids)

    from service.storage.db import make_engine, make_sessionmaker
    from service.storage.models import METRIC, MetricRow

    sessions = make_sessionmaker(make_engine(f"sqlite:///{data_dir / 'metarl.sqlite'}"))
    equal = 0
    compared = [c for c in CSV_COLUMNS if c not in TIMING_COLUMNS]
    with sessions() as session:
        for experiment_id, spec in zip(ids, specs, strict=True):
            stored = (
                session.query(MetricRow)
                .filter(MetricRow.experiment_id == experiment_id)
                .order_by(METRIC.epoch)
                .all()
            )
            reference = [m.to_row() for m in run_in_process(spec)]
            got = [{c: getattr(r, c) for c in compared} for r in stored]
            equal += got == [{c: r[c] for c in compared} for r in reference]

    succeeded = sum(s == "succeeded" for s in statuses.values())
    recoveries = {
        "worker restarts (experiments given back)": sum(
            "worker process exited" in r for r in reasons
        ),
        "released on a lost Ray runtime": sum("Ray runtime was lost" in r for r in reasons),
        "expired leases requeued": sum("expired" in r for r in reasons),
        "resumed from a checkpoint (claims after the first)": sum(r == "claimed" for r in reasons)
        - len(ids),
    }
    print(f"chaos: {len(ids)} experiments x {args.epochs} epochs, schedule seed {args.seed}")
    print(f"faults injected: {dict(injected)}; no target at that moment: {dict(missed)}")
    print(f"recoveries: {recoveries}")
    lost_seconds = wall - epoch_seconds
    print(f"wall {wall:.0f} s, training epochs {epoch_seconds:.0f} s, lost ~{lost_seconds:.0f} s")
    print(
        f"succeeded {succeeded}/{len(ids)}; rows lost {lost}, doubled {doubled}; "
        f"metrics equal to an uninterrupted run: {equal}/{len(ids)}"
    )
    ok = succeeded == len(ids) and lost == 0 and doubled == 0 and equal == len(ids)
    print("OK" if ok else f"FAILED (data in {data_dir})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
