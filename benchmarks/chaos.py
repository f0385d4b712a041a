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
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx

from core.experiment import run_in_process
from core.metrics import CSV_COLUMNS, TIMING_COLUMNS
from core.spec import ExperimentSpec

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("actor", "learner", "worker", "ray", "service", "freeze")
LEASE = 6.0


class Service:
    """`metarl serve` in its own process group, restartable on the same data directory."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = data_dir
        self.process: subprocess.Popen | None = None
        self.url = ""

    def start(self) -> None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        env = {
            **os.environ,
            "METARL_LEASE_SECONDS": str(LEASE),
            "METARL_HEARTBEAT_SECONDS": "1",
            "METARL_POLL_SECONDS": "0.2",
            # A killed service costs its claims an attempt; the sweep must outlive many.
            "METARL_MAX_ATTEMPTS": "50",
            "METARL_RAY_NUM_CPUS": "2",
            "RAY_gcs_rpc_server_reconnect_timeout_s": "10",
        }
        env.pop("RAY_ADDRESS", None)
        log = (self.data_dir / "service.log").open("a")
        serve = ["serve", "--port", str(port), "--data-dir", str(self.data_dir)]
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", *serve],
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.url = f"http://127.0.0.1:{port}"
        deadline = time.time() + 180
        while time.time() < deadline:
            try:
                if httpx.get(f"{self.url}/health", timeout=2).status_code == 200:
                    return
            except httpx.TransportError:
                time.sleep(0.3)
        raise RuntimeError("the service did not start")

    def group(self) -> list[tuple[int, str]]:
        """(pid, command line) of every descendant of the API process (Ray's workers leave its
        process group, so the tree is followed by parent ids)."""
        assert self.process is not None
        children: dict[int, list[int]] = {}
        commands: dict[int, str] = {}
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
                command = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except (OSError, ValueError):
                continue
            pid = int(stat.parent.name)
            children.setdefault(ppid, []).append(pid)
            commands[pid] = command
        members, todo = [], list(children.get(self.process.pid, []))
        while todo:
            pid = todo.pop()
            members.append((pid, commands.get(pid, "")))
            todo += children.get(pid, [])
        return members

    def kill_all(self) -> None:
        assert self.process is not None
        everything = [pid for pid, _ in self.group()]
        os.killpg(self.process.pid, signal.SIGKILL)
        for pid in everything:  # Ray's workers, outside the group
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        self.process.wait()

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(120)
            except subprocess.TimeoutExpired:
                self.kill_all()


def inject(kind: str, service: Service) -> bool:
    """One fault; False if its target was not there (e.g. no actor between experiments)."""
    members = service.group()
    worker = [pid for pid, cmd in members if "service.cli worker" in cmd]
    if kind == "service":
        service.kill_all()
        service.start()
        return True
    if kind == "worker" and worker:
        os.kill(worker[0], signal.SIGKILL)
        return True
    if kind == "freeze" and worker:
        os.kill(worker[0], signal.SIGSTOP)
        time.sleep(LEASE + 2)  # past its lease: its writes must be refused or still owned
        os.kill(worker[0], signal.SIGCONT)
        return True
    targets = {
        "actor": [pid for pid, cmd in members if cmd.startswith("ray::RolloutWorker")],
        "learner": [pid for pid, cmd in members if cmd.startswith("ray::LearnerActor")],
        "ray": [pid for pid, cmd in members if "service.cli worker" not in cmd and "ray" in cmd],
    }.get(kind, [])
    if not targets:
        return False
    for pid in targets if kind == "ray" else targets[:1]:
        with contextlib.suppress(ProcessLookupError):  # it may have died with the others
            os.kill(pid, signal.SIGKILL)
    return True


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
        epochs=args.epochs,
        meta_batch_size=2,
        episodes_per_task=2,
        max_episode_steps=100,
        eval_every=2,
        n_test_tasks=2,
        final_test_tasks=2,
        hidden_sizes=[16],
        spsa_warmup_epochs=1,
    )
    algorithms = ("maml", "maml-spsa-track")
    specs = [
        ExperimentSpec(**fields, algorithm=algorithms[i % 2], seed=i)
        for i in range(args.experiments)
    ]
    rng = random.Random(args.seed)
    data_dir = Path(tempfile.mkdtemp(prefix="chaos-"))
    service = Service(data_dir)
    service.start()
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
                (injected if inject(kind, service) else missed)[kind] += 1
                rows_at_last_fault = progress()[2]
            else:
                time.sleep(0.5)
        wall = time.time() - started
    finally:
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

    from service.db import make_engine, make_sessionmaker
    from service.models import MetricRow

    sessions = make_sessionmaker(make_engine(f"sqlite:///{data_dir / 'metarl.sqlite'}"))
    equal = 0
    compared = [c for c in CSV_COLUMNS if c not in TIMING_COLUMNS]
    with sessions() as session:
        for experiment_id, spec in zip(ids, specs, strict=True):
            stored = (
                session.query(MetricRow)
                .filter(MetricRow.experiment_id == experiment_id)
                .order_by(MetricRow.epoch)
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
