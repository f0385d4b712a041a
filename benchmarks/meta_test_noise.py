"""The noise of a cheaper meta-test (3 episodes after adapting, Meta-World's protocol:
`test_episodes: 3`, `final_test_episodes: 3`) against today's (K = 10).

    python benchmarks/meta_test_noise.py --epochs 10 --seeds 0 1

For each seed: trains reach-v3 (fast env path, the cheap curvature) for `--epochs`, then runs
the final meta-test's collection once on all 50 held-out goals with K = 10 episodes after
adaptation, and keeps every episode's success. From them, for E = 10 (today) and E = 3:

- the score (mean over goals of the success of E episodes), for E = 3 once for each of the
  three disjoint triples of the ten episodes (a direct look at its spread);
- its standard error given the goals (the final meta-test always uses all 50), from each
  goal's success probability estimated on its ten episodes:
  se_E = sqrt(sum_g p_g (1 - p_g) / E) / 50, with p_g (1 - p_g) estimated without bias,
  ten / nine times the plug-in;
- the env steps of a meta-test on these goals, (K + E) x 500 per goal.
The statistic is the mean over 50 goals of episode successes, so its noise at E episodes is
binomial noise within goals (se_3 / se_10 = sqrt(10 / 3) = 1.83 by construction); the
between-goal spread is fixed, since the goals are. What matters is se_3 beside the spread
of the score over training seeds, which it adds to.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from core.algo.sampling import Phase
from core.envs.tasks import TaskRef, n_tasks
from core.run.experiment import adapt_and_sample, run_epochs
from core.run.learner import MetaLearner
from core.specs.model import ExperimentSpec


def per_episode_successes(spec: ExperimentSpec, sampler, learner: MetaLearner) -> np.ndarray:
    """[goals, K] successes of the final meta-test's collection, on every held-out goal."""
    goals = [TaskRef("test", i) for i in range(n_tasks(spec.task, "test"))]
    phases = (Phase.FINAL_PRE, Phase.FINAL_POST)
    _, post = adapt_and_sample(spec, sampler, learner, goals, spec.epochs - 1, phases)
    return np.stack([batch.successes for batch in post])


def standard_error(successes: np.ndarray, episodes: int) -> float:
    """se of the mean over goals of `episodes` episodes' success, the goals fixed."""
    k = successes.shape[1]
    p = successes.mean(axis=1)
    variance = p * (1 - p) * k / (k - 1)  # per episode, unbiased
    return math.sqrt(float(np.sum(variance / episodes))) / len(p)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--rollout-workers", type=int, default=2)
    args = p.parse_args()

    import torch

    from core.run.learner import LEARNER_THREADS
    from workers.cluster import connect_ray
    from workers.rollout import RaySampler

    connect_ray()
    torch.set_num_threads(LEARNER_THREADS)
    print(
        f"{'seed':>4}  {'score E=10':>10} {'se':>6}  {'E=3 triples':>20} {'se':>6}  "
        "steps E=10 / E=3"
    )
    for seed in args.seeds:
        spec = ExperimentSpec(
            task="reach-v3",
            seed=seed,
            epochs=args.epochs,
            eval_every=0,
            final_test_tasks=0,
            curvature="gauss-newton",
            curvature_subsample=5,
        )
        sampler, learner = (
            RaySampler(spec.sampler_config(), args.rollout_workers),
            MetaLearner(spec),
        )
        for _ in run_epochs(spec, sampler, learner):
            pass
        successes = per_episode_successes(spec, sampler, learner)
        sampler.shutdown()
        k, horizon = spec.episodes_per_task, spec.max_episode_steps
        triples = [successes[:, 3 * i : 3 * i + 3].mean() for i in range(k // 3)]
        se_full, se_three = standard_error(successes, k), standard_error(successes, 3)
        steps = [(k + e) * horizon * len(successes) for e in (k, 3)]
        print(
            f"{seed:>4}  {successes.mean():>10.3f} {se_full:>6.3f}  "
            f"{' '.join(f'{t:.3f}' for t in triples):>20} {se_three:>6.3f}  "
            f"{steps[0]:,} / {steps[1]:,}",
            flush=True,
        )


if __name__ == "__main__":
    main()
