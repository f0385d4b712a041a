"""The meta-update alone: exact curvature against Gauss-Newton, whole and subsampled.

    python benchmarks/learner.py --rounds 3

One fixed synthetic batch of the standard size (10 tasks x 10 episodes x 500 steps, random
observations and rewards), the standard spec, LEARNER_THREADS threads. Per round, in turn:
the meta-update with `curvature: exact`, `gauss-newton`, and `gauss-newton` with
`curvature_subsample: 5`. Prints the median seconds, the ratio to exact, and how far each
step is from the exact one (relative L2 distance of the parameter change).

Then, how close each update is to the hardware: every matrix product it runs (mm,
addmm, bmm, forward and backward) is recorded with its shapes, counted in FLOPs and
replayed alone, back to back, on the same threads. The replay is what those products cost
at this machine's matmul speed; its ratio to the update's time is the share of the
update that is matmul work at that speed (the rest: elementwise ops, autograd, Python).
"""

from __future__ import annotations

# First: `core` sets the project's OpenMP wait policy, which libgomp reads once, when torch
# loads it. Imported after torch, the update here would spin at barriers as no learner does.
import core  # noqa: F401

# isort: split
import argparse
import statistics
import time
from typing import Any

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from core.algo.policy import flatten
from core.algo.sampling import EpisodeBatch
from core.run.learner import LEARNER_THREADS, MetaLearner
from core.specs.model import ExperimentSpec

MODES: dict[str, dict[str, Any]] = {
    "exact": {"curvature": "exact"},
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


MATMULS = {torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default}


class MatmulRecorder(TorchDispatchMode):
    """Records (op, argument shapes, dtype) of every matrix product dispatched inside it."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[Any, list[torch.Size], torch.dtype]] = []

    def __torch_dispatch__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None) -> Any:
        if func in MATMULS:
            tensors = [a for a in args if isinstance(a, torch.Tensor)]
            self.calls.append((func, [t.shape for t in tensors], tensors[-1].dtype))
        return func(*args, **(kwargs or {}))


def matmul_flops(func: Any, shapes: list[torch.Size]) -> int:
    """2 m n k for mm / addmm (the bias add ignored), times the batch for bmm."""
    a, b = shapes[-2], shapes[-1]
    if func is torch.ops.aten.bmm.default:
        return 2 * a[0] * a[1] * a[2] * b[2]
    return 2 * a[0] * a[1] * b[1]


def replay_seconds(calls: list[tuple[Any, list[torch.Size], torch.dtype]], repeats: int) -> float:
    """The recorded products alone, on random operands, the best of `repeats` passes. One set
    of operands per distinct shape, as the update reuses its cached activations (a fresh set
    per call would hold every product's operands at once: tens of GB at 2 x 512)."""
    by_shape: dict[tuple[tuple[torch.Size, ...], torch.dtype], list[torch.Tensor]] = {}
    for _, shapes, dtype in calls:
        key = (tuple(shapes), dtype)
        if key not in by_shape:
            by_shape[key] = [torch.randn(shape, dtype=dtype) for shape in shapes]
    operands = [by_shape[(tuple(shapes), dtype)] for _, shapes, dtype in calls]
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        for (func, _, _), args in zip(calls, operands, strict=True):
            func(*args)
        best = min(best, time.perf_counter() - started)
    return best


def hardware_share(mode: str, spec: ExperimentSpec, pre, post, update_seconds: float) -> None:
    learner = MetaLearner(spec)
    with MatmulRecorder() as recorder:
        learner.meta_update(post, 0, list(range(len(pre))), pre=pre)
    flops = sum(matmul_flops(func, shapes) for func, shapes, _ in recorder.calls)
    alone = replay_seconds(recorder.calls, repeats=3)
    print(
        f"{mode}: {len(recorder.calls)} matrix products, {flops / 1e9:.1f} GFLOP; "
        f"{flops / update_seconds / 1e9:.1f} GFLOP/s in the update, "
        f"{flops / alone / 1e9:.1f} GFLOP/s replayed alone ({alone:.2f} s): "
        f"the update runs at {alone / update_seconds:.0%} of this machine's matmul speed"
    )


def batch_parser(description: str) -> argparse.ArgumentParser:
    """--rounds and the synthetic batch's size (the standard one by default)."""
    p = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawTextHelpFormatter
    )
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--tasks", type=int, default=10)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument(
        "--hidden", type=int, nargs="+", default=[128, 128], help="the policy's hidden sizes"
    )
    return p


def learner_parser() -> argparse.ArgumentParser:
    p = batch_parser(__doc__ or "")
    p.add_argument(
        "--modes",
        nargs="+",
        choices=list(MODES),
        default=list(MODES),
        help="the updates to time (the step gap needs exact among them)",
    )
    return p


def main() -> None:
    args = learner_parser().parse_args()
    modes = {m: MODES[m] for m in args.modes}
    torch.set_num_threads(LEARNER_THREADS)
    pre, post = synthetic_batch(np.random.default_rng(0), args.tasks, args.episodes, args.steps)
    seconds: dict[str, list[float]] = {m: [] for m in modes}
    steps: dict[str, torch.Tensor] = {}
    for _ in range(args.rounds):
        for mode, fields in modes.items():
            spec = ExperimentSpec(
                task="reach-v3", meta_batch_size=args.tasks, hidden_sizes=args.hidden, **fields
            )
            took, steps[mode] = step(spec, pre, post)
            seconds[mode].append(took)
    print(
        f"batch {args.tasks} x {args.episodes} x {args.steps}, hidden {args.hidden}, "
        f"{LEARNER_THREADS} threads"
    )
    for mode in modes:
        median = statistics.median(seconds[mode])
        against_exact = ""
        if "exact" in modes:
            gap = float((steps[mode] - steps["exact"]).norm() / steps["exact"].norm())
            against_exact = (
                f"  x{statistics.median(seconds['exact']) / median:4.2f}  step gap {gap:.1e}"
            )
        print(f"{mode:<16} median {median:6.2f} s{against_exact}")
    for mode, fields in modes.items():
        spec = ExperimentSpec(
            task="reach-v3", meta_batch_size=args.tasks, hidden_sizes=args.hidden, **fields
        )
        hardware_share(mode, spec, pre, post, statistics.median(seconds[mode]))


if __name__ == "__main__":
    main()
