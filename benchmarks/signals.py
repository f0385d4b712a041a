"""How much of each candidate weight signal is the task's: per-task repeatability on a real run.

    python benchmarks/signals.py --seeds 0 1            # reach-v3, the study's configuration
    python benchmarks/signals.py --task push-v3 --epochs 10
    python benchmarks/signals.py --seeds 0 1 --looks looks.json     # keep the looks ...
    python benchmarks/signals.py --replay looks.json                # ... and replay them

Runs maml in this process on the weighting study's configuration and records, for every
meta-batch slot of every epoch, the task's pre- and post-adaptation mean return and success
rate. Three candidate difficulty signals l_i (larger = harder) are computed from them:

    return-gap     1 - R'_i / R_max                     (what the weightings are fed today)
    failure-rate   1 - S'_i
    no-improvement 1 - (R'_i - R_i) / R_max            (a task the inner step helps little)

Each look is centred on its batch's mean (the level drifts as the policy learns; a task's
difficulty is its place among the tasks it is drawn with). Printed per signal and seed:

  - repeatability: r, over the train tasks drawn at least twice, between a task's first
    centred look and the mean of its later ones;
  - between-task share: the variance of the per-task means, less the part their noise
    explains, over the variance of all looks (one-way random effects);
  - looks per task.

Then, for the return gap, the direct update (core/weighting/rules.py) replayed on the recorded
looks for each prior strength k and temperature tau: how well the estimate before an epoch
predicts that epoch's centred signal (r over the batch, mean over the epochs after the
warm-up), and the spread max/min of the weights it applies (median over those epochs), for
tilted at each tau and for uncertainty.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.algo.policy import NumpyParams  # noqa: E402
from core.algo.sampling import EpisodeBatch  # noqa: E402
from core.run.experiment import local_sampler, run_epochs  # noqa: E402
from core.run.learner import LEARNER_THREADS, MetaLearner, UpdateStats  # noqa: E402
from core.specs.model import ExperimentSpec  # noqa: E402
from core.weighting import rules  # noqa: E402
from core.weighting.rules import MAX_STEP_REWARD  # noqa: E402

WARMUP = 5  # the study's weighting.warmup_epochs


class RecordingLearner(MetaLearner):
    """A MetaLearner that keeps, per epoch, each slot's task and pre/post return and success."""

    def __init__(self, spec: ExperimentSpec) -> None:
        super().__init__(spec)
        self.pre: dict[tuple[int, int], tuple[float, float]] = {}
        self.looks: list[tuple[int, int, float, float, float, float]] = []

    def adapt(
        self,
        batches: list[EpisodeBatch],
        keep: int | None = None,
        slots: Sequence[int] | None = None,
    ) -> list[NumpyParams]:
        if keep is not None:
            for slot, batch in zip(slots or range(len(batches)), batches, strict=True):
                self.pre[(keep, slot)] = (batch.mean_return, batch.success_rate)
        return super().adapt(batches, keep, slots)

    def meta_update(
        self,
        post: list[EpisodeBatch],
        epoch: int,
        task_indices: list[int],
        pre: list[EpisodeBatch] | None = None,
    ) -> UpdateStats:
        for slot, (task, batch) in enumerate(zip(task_indices, post, strict=True)):
            r_pre, s_pre = self.pre.pop((epoch, slot))
            self.looks.append((epoch, task, r_pre, s_pre, batch.mean_return, batch.success_rate))
        return super().meta_update(post, epoch, task_indices, pre)


def signals(
    looks: list[tuple[int, int, float, float, float, float]], horizon: int
) -> dict[str, list[tuple[int, int, float]]]:
    """(epoch, task, centred signal) for each candidate."""
    r_max = MAX_STEP_REWARD * horizon
    raw = {
        "return-gap": [(e, t, 1 - r_post / r_max) for e, t, _, _, r_post, _ in looks],
        "failure-rate": [(e, t, 1 - s_post) for e, t, _, _, _, s_post in looks],
        "no-improvement": [
            (e, t, 1 - (r_post - r_pre) / r_max) for e, t, r_pre, _, r_post, _ in looks
        ],
    }
    out = {}
    for name, values in raw.items():
        by_epoch: dict[int, list[float]] = {}
        for e, _, v in values:
            by_epoch.setdefault(e, []).append(v)
        means = {e: statistics.fmean(v) for e, v in by_epoch.items()}
        out[name] = [(e, t, v - means[e]) for e, t, v in values]
    return out


def summary(centred: list[tuple[int, int, float]]) -> tuple[float | None, float, float]:
    """(repeatability r, between-task variance share, mean looks per task)."""
    by_task: dict[int, list[float]] = {}
    for _, t, v in sorted(centred):
        by_task.setdefault(t, []).append(v)
    again = [v for v in by_task.values() if len(v) > 1]
    first = np.array([v[0] for v in again])
    later = np.array([statistics.fmean(v[1:]) for v in again])
    r = None
    if len(again) > 2 and first.std() > 0 and later.std() > 0:
        r = float(np.corrcoef(first, later)[0, 1])
    values = np.array([v for _, _, v in centred])
    total = values.var(ddof=1)
    within = statistics.fmean([np.var(v, ddof=1) for v in again]) if again else total
    looks = np.array([len(v) for v in by_task.values()])
    task_means = np.array([statistics.fmean(v) for v in by_task.values()])
    between = max(task_means.var(ddof=1) - within * float(np.mean(1 / looks)), 0.0)
    return r, (between / total if total > 0 else 0.0), float(looks.mean())


def replay_direct(
    looks: list[tuple[int, int, float, float, float, float]], spec: ExperimentSpec
) -> tuple[float, float]:
    """(mean predictive r, median max/min of the applied weights) of the direct update."""
    config = spec.weighting_config()
    state = rules.initial_state(config, spec.meta_batch_size)
    r_max = MAX_STEP_REWARD * spec.max_episode_steps
    by_epoch: dict[int, list[tuple[int, float]]] = {}
    for e, t, _, _, r_post, _ in looks:
        by_epoch.setdefault(e, []).append((t, 1 - r_post / r_max))
    predictive, spread = [], []
    for epoch in sorted(by_epoch):
        index = torch.tensor([t for t, _ in by_epoch[epoch]])
        signal = torch.tensor([v for _, v in by_epoch[epoch]], dtype=torch.float64)
        if epoch >= WARMUP:
            estimate = rules.estimated_signal(config, state.estimate)[index]
            r = rules.correlation(estimate, signal)
            if r is not None:
                predictive.append(r)
            p = rules.designed_weights(config, state.estimate, index)
            spread.append(float(p.max() / p.min()))
        state = rules.update(config, state, index, signal, epoch=epoch, seed=spec.seed)
    return statistics.fmean(predictive), statistics.median(spread)


def study_spec(task: str, seed: int, epochs: int) -> ExperimentSpec:
    """maml on the weighting study's configuration, without meta-tests."""
    return ExperimentSpec(
        task=task,
        seed=seed,
        epochs=epochs,
        env_backend="fast",
        curvature="gauss-newton",
        curvature_subsample=5,
        eval_every=0,
        final_test_tasks=0,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", default="reach-v3")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--looks", type=Path, help="write every seed's looks to this JSON file")
    p.add_argument("--replay", type=Path, help="read the looks from this file; run nothing")
    args = p.parse_args()
    torch.set_num_threads(LEARNER_THREADS)
    looks_by_seed: dict[int, list] = {}
    if args.replay:
        looks_by_seed = {int(s): v for s, v in json.loads(args.replay.read_text()).items()}
    for seed in [] if args.replay else args.seeds:
        spec = study_spec(args.task, seed, args.epochs)
        learner = RecordingLearner(spec)
        for _ in run_epochs(spec, local_sampler(spec), learner):
            pass
        looks_by_seed[seed] = learner.looks
    if args.looks:
        args.looks.write_text(json.dumps(looks_by_seed))
    print("task seed signal repeatability between-share looks/task")
    for seed, looks in looks_by_seed.items():
        spec = study_spec(args.task, seed, args.epochs)
        for name, centred in signals(looks, spec.max_episode_steps).items():
            r, share, per_task = summary(centred)
            r_text = "-" if r is None else f"{r:+.2f}"
            print(f"{args.task} {seed} {name} {r_text} {share:.2f} {per_task:.1f}", flush=True)
        print("task seed weighting k tau predictive-r median-max/min")
        for k in (0.0, 0.5, 1.0, 2.0, 4.0):
            for kind, tau in [("uncertainty", 0.25)] + [("tilted", t) for t in (0.25, 0.1, 0.05)]:
                weights = {"kind": kind, "by": "task", "signal": "return-gap"}
                weights |= {"update": "direct", "prior_looks": k}
                if kind == "tilted":
                    weights["temperature"] = tau
                direct = ExperimentSpec(
                    task=args.task, algorithm="maml-spsa-delta", weighting=weights
                )
                r, ratio = replay_direct(looks, direct)
                print(f"{args.task} {seed} {kind} {k} {tau} {r:+.2f} {ratio:.2f}", flush=True)


if __name__ == "__main__":
    main()
