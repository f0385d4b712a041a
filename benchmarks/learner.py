"""The meta-update alone: exact curvature against Gauss-Newton, whole and subsampled.

    python benchmarks/learner.py --rounds 3

One fixed synthetic batch of the standard size (10 tasks x 10 episodes x 500 steps, random
observations and rewards), the standard spec, LEARNER_THREADS threads. Per round, in turn:
the meta-update with `curvature: exact`, `gauss-newton`, and `gauss-newton` with
`curvature_subsample: 5`. Prints the median seconds, the ratio to exact, and how far each
step is from the exact one (relative L2 distance of the parameter change).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from core.learner import LEARNER_THREADS, MetaLearner
from core.policy import flatten
from core.sampling import EpisodeBatch
from core.spec import ExperimentSpec

MODES = {
    "exact": {},
    "gauss-newton": {"curvature": "gauss-newton"},
    "gauss-newton/5": {"curvature": "gauss-newton", "curvature_subsample": 5},
}


def synthetic_batch(rng: np.random.Generator, tasks: int, episodes: int, steps: int):
    def one() -> EpisodeBatch:
        return EpisodeBatch(
            rng.standard_normal((episodes, steps, 39), dtype=np.float32),
            rng.uniform(-1, 1, (episodes, steps, 4)).astype(np.float32),
            rng.random((episodes, steps), dtype=np.float32),
            np.zeros(episodes, bool),
        )

    return [one() for _ in range(tasks)], [one() for _ in range(tasks)]


def step(spec: ExperimentSpec, pre, post) -> tuple[float, torch.Tensor]:
    learner = MetaLearner(spec)
    before = flatten(learner.theta)
    started = time.perf_counter()
    learner.meta_update(post, 0, list(range(len(pre))), pre=pre)
    return time.perf_counter() - started, flatten(learner.theta) - before


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--tasks", type=int, default=10)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--steps", type=int, default=500)
    args = p.parse_args()
    torch.set_num_threads(LEARNER_THREADS)
    pre, post = synthetic_batch(np.random.default_rng(0), args.tasks, args.episodes, args.steps)
    seconds: dict[str, list[float]] = {m: [] for m in MODES}
    steps: dict[str, torch.Tensor] = {}
    for _ in range(args.rounds):
        for mode, fields in MODES.items():
            spec = ExperimentSpec(task="reach-v3", meta_batch_size=args.tasks, **fields)
            took, steps[mode] = step(spec, pre, post)
            seconds[mode].append(took)
    exact = statistics.median(seconds["exact"])
    print(f"batch {args.tasks} x {args.episodes} x {args.steps}, {LEARNER_THREADS} threads")
    for mode in MODES:
        median = statistics.median(seconds[mode])
        gap = float((steps[mode] - steps["exact"]).norm() / steps["exact"].norm())
        print(f"{mode:<16} median {median:6.2f} s  x{exact / median:4.2f}  step gap {gap:.1e}")


if __name__ == "__main__":
    main()
