"""Where the meta-update's time goes: its phases, timed inside one default update.

    python benchmarks/update_phases.py --rounds 3
    python benchmarks/update_phases.py --tasks 20 --hidden 512 512   # ML10, Meta-World+'s policy

One fixed synthetic batch of the standard size (10 tasks x 10 episodes x 500 steps), the
default spec (`curvature: gauss-newton`), LEARNER_THREADS threads. D_i are adapted first,
as an epoch adapts them during sampling, so the update timed is the one an epoch waits for.
Its phases, each timed by a wrapper around the function that does it:

  advantages   the baseline's fit and GAE on each D'_i (`compute_advantages`);
  gradient     the outer losses' gradient through the inner step (`meta_gradient`);
  curvature    every product with J^T F J (conjugate gradient's, and the one that sizes
               the step), with how many there were;
  cg           conjugate gradient itself, less its products;
  line search  the trial points' losses and KLs (`backtracking_line_search`);
  other        the rest of `meta_update` (the outer data, Python, copies).
"""

from __future__ import annotations

# First: `core` sets the project's OpenMP wait policy before torch loads (see learner.py).
import core

# isort: split
import statistics
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from learner import batch_parser, synthetic_batch  # benchmarks/learner.py, beside this script

import core.algo.curvature
import core.algo.maml
import core.algo.trpo
import core.run.learner
from core.run.learner import LEARNER_THREADS, MetaLearner
from core.specs.model import ExperimentSpec

PHASES = ("advantages", "gradient", "curvature", "cg", "line search", "other")


class Clock:
    """Seconds spent inside each wrapped function, by phase."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.products = 0
        self.in_cg = False

    def wrap(self, module: Any, name: str, phase: str) -> None:
        inner: Callable[..., Any] = getattr(module, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            started = time.perf_counter()
            self.in_cg = phase == "cg"
            try:
                return inner(*args, **kwargs)
            finally:
                self.in_cg = False
                self.seconds[phase] += time.perf_counter() - started

        setattr(module, name, timed)

    def wrap_product(self, module: Any, name: str) -> None:
        """A function that returns the curvature product: time each product it makes."""
        make: Callable[..., Any] = getattr(module, name)

        def making(*args: Any, **kwargs: Any) -> Callable[[torch.Tensor], torch.Tensor]:
            product = make(*args, **kwargs)

            def timed(v: torch.Tensor) -> torch.Tensor:
                started = time.perf_counter()
                try:
                    result: torch.Tensor = product(v)
                    return result
                finally:
                    seconds = time.perf_counter() - started
                    self.seconds["curvature"] += seconds
                    self.seconds["cg products"] += seconds if self.in_cg else 0.0
                    self.products += 1

            return timed

        setattr(module, name, making)


def main() -> None:
    args = batch_parser(__doc__ or "").parse_args()
    torch.set_num_threads(LEARNER_THREADS)
    clock = Clock()
    clock.wrap(core.algo.maml, "compute_advantages", "advantages")
    clock.wrap(core.run.learner, "meta_gradient", "gradient")
    clock.wrap_product(core.run.learner, "kl_curvature_product")
    clock.wrap(core.algo.trpo, "conjugate_gradient", "cg")
    clock.wrap(core.run.learner, "backtracking_line_search", "line search")
    spec = ExperimentSpec(task="reach-v3", meta_batch_size=args.tasks, hidden_sizes=args.hidden)
    pre, post = synthetic_batch(np.random.default_rng(0), args.tasks, args.episodes, args.steps)
    rounds: list[dict[str, float]] = []
    products: list[int] = []
    for _ in range(args.rounds):
        learner = MetaLearner(spec)
        learner.adapt(pre, keep=0)
        clock.seconds.clear()
        clock.products = 0
        started = time.perf_counter()
        learner.meta_update(post, 0, list(range(len(post))))
        total = time.perf_counter() - started
        shares = dict(clock.seconds)
        shares["cg"] = shares.get("cg", 0.0) - shares.pop("cg products", 0.0)
        shares["other"] = total - sum(shares.get(p, 0.0) for p in PHASES[:-1])
        shares["total"] = total
        rounds.append(shares)
        products.append(clock.products)
    print(
        f"one default meta-update, {args.tasks} x {args.episodes} x {args.steps}, hidden "
        f"{args.hidden}, medians:"
    )
    total = statistics.median(r["total"] for r in rounds)
    print(f"  {'total':<12}{total:8.2f} s")
    for phase in PHASES:
        seconds = statistics.median(r.get(phase, 0.0) for r in rounds)
        print(f"  {phase:<12}{seconds:8.2f} s  {seconds / total:6.1%}")
    print(f"  ({statistics.median(products):.0f} curvature products an update)")


if __name__ == "__main__":
    main()
