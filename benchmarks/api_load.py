"""API latency under polling load while an experiment trains, and the training slowdown.

    python benchmarks/api_load.py --rate 50 --threads 8 --epochs 12 [--conditional]

Starts `metarl serve` on a fresh data directory, trains one experiment without load (the
baseline), then the same experiment again while `--threads` clients poll
GET /experiments/{id} and GET /experiments/{id}/metrics?after=N at `--rate` requests/s in
total. Prints requests/s, p50/p99/max latency, and the median epoch time of both runs.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def start_server(data_dir: Path, port: int) -> subprocess.Popen:
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "service.cli",
            "serve",
            "--port",
            str(port),
            "--data-dir",
            str(data_dir),
        ],
        cwd=ROOT,
        stdout=(data_dir / "server.log").open("w"),
        stderr=subprocess.STDOUT,
        env={**os.environ, "METARL_POLL_SECONDS": "0.2"},
        start_new_session=True,
    )
    for _ in range(600):
        try:
            if httpx.get(f"http://127.0.0.1:{port}/health").status_code == 200:
                return process
        except httpx.TransportError:
            time.sleep(0.2)
    raise SystemExit("server did not start")


def train(api: httpx.Client, spec: dict) -> int:
    experiment_id = api.post("/experiments", json=spec).json()["id"]
    while api.get(f"/experiments/{experiment_id}").json()["status"] in ("queued",):
        time.sleep(0.1)
    return experiment_id


def wait_done(api: httpx.Client, experiment_id: int) -> list[float]:
    while api.get(f"/experiments/{experiment_id}").json()["status"] == "running":
        time.sleep(0.2)
    rows = api.get(f"/experiments/{experiment_id}/metrics").json()
    return [r["epoch_seconds"] for r in rows]


def poll(
    url: str,
    experiment_id: int,
    interval: float,
    stop: threading.Event,
    latencies: list[float],
    errors: list[int],
    conditional: bool,
) -> None:
    """Poll as a dashboard does; `conditional`: send each path's last ETag (304 if unchanged)."""
    after = -1
    tags: dict[str, str] = {}
    with httpx.Client(base_url=url, timeout=10) as client:
        next_at = time.perf_counter()
        i = 0
        while not stop.is_set():
            path = (
                f"/experiments/{experiment_id}"
                if i % 2 == 0
                else f"/experiments/{experiment_id}/metrics?after={after}"
            )
            headers = {"If-None-Match": tags[path]} if conditional and path in tags else {}
            started = time.perf_counter()
            response = client.get(path, headers=headers)
            latencies.append(time.perf_counter() - started)
            if response.status_code == 200 and "etag" in response.headers:
                tags[path] = response.headers["etag"]
            if response.status_code not in (200, 304):
                errors.append(response.status_code)
            elif response.status_code == 200 and i % 2 == 1 and response.json():
                after = response.json()[-1]["epoch"]
            i += 1
            next_at += interval
            time.sleep(max(0.0, next_at - time.perf_counter()))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rate", type=float, default=50.0, help="requests/s, all threads together")
    p.add_argument("--threads", type=int, default=8)
    p.add_argument("--epochs", type=int, default=12)
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--conditional", action="store_true", help="clients send If-None-Match (ETags)")
    args = p.parse_args()

    spec = {
        "task": "reach-v3",
        "seed": 0,
        "epochs": args.epochs,
        "meta_batch_size": 4,
        "episodes_per_task": 4,
        "max_episode_steps": 250,
        "eval_every": 0,
    }
    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(Path(tmp), args.port)
        url = f"http://127.0.0.1:{args.port}"
        try:
            with httpx.Client(base_url=url, timeout=30) as api:
                baseline = wait_done(api, train(api, spec))
                experiment_id = train(api, spec)
                stop = threading.Event()
                latencies: list[float] = []
                errors: list[int] = []
                threads = [
                    threading.Thread(
                        target=poll,
                        args=(
                            url,
                            experiment_id,
                            args.threads / args.rate,
                            stop,
                            latencies,
                            errors,
                            args.conditional,
                        ),
                    )
                    for _ in range(args.threads)
                ]
                started = time.perf_counter()
                for t in threads:
                    t.start()
                loaded = wait_done(api, experiment_id)
                stop.set()
                for t in threads:
                    t.join()
                elapsed = time.perf_counter() - started
        finally:
            server.send_signal(signal.SIGTERM)
            server.wait(120)

    ms = sorted(x * 1000 for x in latencies)
    # The first epoch includes actor start-up; compare the steady state.
    base, load = statistics.median(baseline[1:]), statistics.median(loaded[1:])
    print(
        f"{len(ms)} requests in {elapsed:.1f} s = {len(ms) / elapsed:.1f} req/s "
        f"({args.threads} threads, target {args.rate:.0f} req/s), errors: {len(errors)}"
    )
    print(
        f"latency ms: p50 {ms[len(ms) // 2]:.1f}  p99 {ms[int(len(ms) * 0.99)]:.1f}  "
        f"max {ms[-1]:.1f}"
    )
    print(
        f"median epoch s: no load {base:.2f}  under load {load:.2f}  "
        f"slowdown {100 * (load / base - 1):+.1f}%"
    )


if __name__ == "__main__":
    main()
