"""The meta-update on a busy machine: OpenMP threads that spin at barriers against sleeping ones.

    python benchmarks/learner_load.py --hogs 2 --rounds 3

Starts `--hogs` busy processes (what rollout actors are to the learner), then times one
meta-update of a fixed synthetic batch in a fresh process under each OpenMP wait policy,
alternating, and prints the medians, their ratios to PASSIVE, and whether the updates are
bit-identical (they must be: the policy changes scheduling, not the work split). libgomp's
policies: ACTIVE spins at a barrier without end, PASSIVE sleeps at once, `unset` (no
OMP_WAIT_POLICY) spins GOMP_SPINCOUNT = 300,000 rounds, then sleeps, and `spin:N` spins N.
`--threads 1 2` times each policy with each torch thread count (the project fixes 2: the
count decides the bits, so digests are compared within a count); `--curvature gauss-newton`
times the default update in place of `exact`.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
UPDATE = """
import hashlib, time
import numpy as np, torch
from core.run.learner import MetaLearner
from core.algo.policy import flatten
from core.algo.sampling import EpisodeBatch
from core.specs.model import ExperimentSpec

torch.set_num_threads({threads})
rng = np.random.default_rng(0)
T, K, H = {tasks}, {episodes}, {steps}
def batch():
    return EpisodeBatch(
        rng.standard_normal((K, H, 39), dtype=np.float32),
        rng.standard_normal((K, H, 4), dtype=np.float32),
        rng.random((K, H), dtype=np.float32),
        np.zeros(K, bool),
    )
pre, post = [batch() for _ in range(T)], [batch() for _ in range(T)]
learner = MetaLearner(ExperimentSpec(task="reach-v3", meta_batch_size=T, curvature="{curvature}"))
started = time.perf_counter()
learner.meta_update(post, 0, list(range(T)), pre=pre)
seconds = time.perf_counter() - started
print(seconds, hashlib.sha256(flatten(learner.theta).numpy().tobytes()).hexdigest())
"""


def hog() -> None:
    while True:
        pass


def one_update(policy: str, threads: int, args: argparse.Namespace) -> tuple[float, str]:
    code = UPDATE.format(
        tasks=args.tasks,
        episodes=args.episodes,
        steps=args.steps,
        threads=threads,
        curvature=args.curvature,
    )
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env["PYTHONPATH"] = str(ROOT)
    if policy.startswith("spin:"):
        env["GOMP_SPINCOUNT"] = policy.removeprefix("spin:")
    elif policy != "unset":
        env["OMP_WAIT_POLICY"] = policy
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    seconds, digest = out.stdout.split()
    return float(seconds), digest


def wait_policy(text: str) -> str:
    """ACTIVE, PASSIVE, unset or spin:N (argparse's type)."""
    count = text.removeprefix("spin:")
    if text in ("ACTIVE", "PASSIVE", "unset") or (text.startswith("spin:") and count.isdigit()):
        return text
    raise argparse.ArgumentTypeError(f"{text!r}: ACTIVE, PASSIVE, unset or spin:N")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--hogs", type=int, default=2, help="busy processes beside the learner")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--tasks", type=int, default=10)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument(
        "--policies",
        nargs="+",
        default=["ACTIVE", "PASSIVE", "unset"],
        type=wait_policy,
        metavar="P",
    )
    p.add_argument("--curvature", choices=("exact", "gauss-newton"), default="exact")
    p.add_argument(
        "--threads", type=int, nargs="+", default=[2], help="torch threads (the project: 2)"
    )
    args = p.parse_args()
    configs = [(policy, threads) for threads in args.threads for policy in args.policies]

    hogs = [mp.Process(target=hog, daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    try:
        times: dict[tuple[str, int], list[float]] = {config: [] for config in configs}
        # The thread count splits the reductions, hence the bits: compare within a count.
        digests: dict[int, set[str]] = {threads: set() for threads in args.threads}
        for r in range(args.rounds):
            for policy, threads in configs if r % 2 == 0 else reversed(configs):
                seconds, digest = one_update(policy, threads, args)
                times[policy, threads].append(seconds)
                digests[threads].add(digest)
    finally:
        for h in hogs:
            h.terminate()
    print(f"{args.hogs} busy processes; batch {args.tasks} x {args.episodes} x {args.steps}")
    medians = {config: statistics.median(seconds) for config, seconds in times.items()}
    first = configs[0]
    for (policy, threads), median in medians.items():
        rounds = ", ".join(f"{s:.2f}" for s in times[policy, threads])
        print(
            f"{policy:<12} {threads} threads  median {median:7.2f} s ({rounds})"
            f"  {median / medians[first]:.2f}x {first[0]}, {first[1]} threads"
        )
    same = all(len(d) == 1 for d in digests.values())
    print(f"bit-identical across policies, for each thread count: {same}")


if __name__ == "__main__":
    main()
