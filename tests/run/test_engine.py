"""The engine on real Meta-World environments."""

import numpy as np
import pytest
import torch

from core.algo.policy import PolicyConfig, flatten, init_params, to_numpy
from core.algo.sampling import LocalSampler, Phase, SeedKey, collect_episodes
from core.envs.tasks import Benchmark, StepEach, TaskRef, sample_train_tasks
from core.run.experiment import adapt_and_sample, local_sampler, run_epochs
from core.run.learner import MetaLearner
from core.run.metrics import TIMING_COLUMNS
from tests.core.conftest import tiny_spec


class ScriptedEnv:
    """Reports success at exactly one step (or never): isolates the success bookkeeping."""

    def __init__(self, success_step: int | None) -> None:
        self.success_step = success_step

    def set_task(self, task) -> None:
        self.t = 0

    def reset(self):
        self.t = 0
        return np.zeros(39, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        info = {"success": float(self.t - 1 == self.success_step)}
        return np.zeros(39, dtype=np.float32), 0.0, False, self.t >= 10, info


def test_an_episode_succeeds_if_success_is_set_at_any_step():
    policy = PolicyConfig(hidden_sizes=(4,))
    params = to_numpy(init_params(policy, 0))
    envs = [ScriptedEnv(3), ScriptedEnv(None), ScriptedEnv(9)]
    key = SeedKey(0, 0, Phase.TRAIN_PRE, 0)
    batch = collect_episodes(StepEach(envs), None, policy, params, key, 10)
    assert batch.successes.tolist() == [True, False, True]
    assert batch.success_rate == pytest.approx(2 / 3)
    assert batch.observations.shape == (3, 10, 39) and batch.rewards.shape == (3, 10)


class RecordingSampler:
    """A `Sampler` that remembers which (phase, task) groups it was asked for."""

    def __init__(self, sampler: LocalSampler) -> None:
        self.sampler = sampler
        self.seen: list[tuple[Phase, TaskRef]] = []

    def sample(self, requests):
        self.seen += [(r.seed.phase, r.task) for r in requests]
        return self.sampler.sample(requests)

    def sample_then(self, requests, follow_up):
        def recorded(i, batch):
            request = follow_up(i, batch)
            self.seen.append((request.seed.phase, request.task))
            return request

        self.seen += [(r.seed.phase, r.task) for r in requests]
        return self.sampler.sample_then(requests, recorded)


def run_tiny(spec):
    learner = MetaLearner(spec)
    sampler = RecordingSampler(local_sampler(spec))
    return list(run_epochs(spec, sampler, learner)), sampler


def test_meta_train_uses_train_tasks_and_meta_test_only_held_out_tasks():
    spec = tiny_spec(epochs=3, meta_batch_size=3, n_test_tasks=3)
    rows, sampler = run_tiny(spec)
    train = {ref for phase, ref in sampler.seen if phase in (Phase.TRAIN_PRE, Phase.TRAIN_POST)}
    test = {ref for phase, ref in sampler.seen if phase in (Phase.TEST_PRE, Phase.TEST_POST)}
    assert train and test
    assert {r.split for r in train} == {"train"} and {r.split for r in test} == {"test"}
    assert len(test) == 3  # the same fixed held-out tasks every evaluation
    bench = Benchmark(spec.env_config())
    # The held-out split really holds other goals than the train split.
    env = bench.make_env(spec.task)
    goals = {}
    for split in ("train", "test"):
        goals[split] = set()
        for i in range(bench.n_tasks(split)):
            env.set_task(bench.task(TaskRef(split, i)))
            env.reset()
            goals[split].add(tuple(np.round(env._target_pos, 6)))
    assert not goals["train"] & goals["test"]
    assert all(r.test_success is not None for r in rows)


def strip_timings(rows):
    return [{k: v for k, v in r.to_row().items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.mark.parametrize("algorithm", ["maml", "maml-spsa-track"])
def test_same_spec_and_seed_give_identical_metrics(algorithm):
    spec = tiny_spec(algorithm=algorithm, epochs=3)
    first, _ = run_tiny(spec)
    second, _ = run_tiny(spec)
    assert strip_timings(first) == strip_timings(second)
    other, _ = run_tiny(tiny_spec(algorithm=algorithm, epochs=3, seed=1))
    assert strip_timings(other) != strip_timings(first)


def test_a_real_learning_signal_moves_theta_and_spsa_weights():
    rows, _ = run_tiny(
        tiny_spec(
            algorithm="maml-spsa-delta",
            epochs=3,
            weighting={"alpha": 5.0, "beta": 0.05, "min_weight": 0.01},
        )
    )
    assert any(r.ls_step >= 0 for r in rows)
    assert all(0.0 <= r.mean_kl <= 0.01 + 1e-9 for r in rows)
    weights = [r.spsa_weights for r in rows]
    assert weights[0] is not None and weights[-1] != (0.5, 0.5)


def test_tasks_adapted_one_at_a_time_in_any_order_give_the_same_meta_update():
    """What the pipelined sampler does: each task adapted on its own call, as it arrives."""
    spec = tiny_spec(meta_batch_size=3)
    tasks = sample_train_tasks(spec.task, spec.meta_batch_size, spec.seed, 0)
    phases = (Phase.TRAIN_PRE, Phase.TRAIN_POST)
    pre, post = adapt_and_sample(spec, local_sampler(spec), MetaLearner(spec), tasks, 0, phases)
    indices = [t.index for t in tasks]

    whole = MetaLearner(spec)
    whole.adapt(pre, keep=0)
    whole.meta_update(post, 0, indices)
    parts = MetaLearner(spec)
    for slot in (2, 0, 1):
        parts.adapt([pre[slot]], keep=0, slots=[slot])
    parts.meta_update(post, 0, indices)
    assert torch.equal(flatten(whole.theta), flatten(parts.theta))

    missing = MetaLearner(spec)
    missing.adapt(pre[:2], keep=0)
    with pytest.raises(RuntimeError, match="not adapted"):
        missing.meta_update(post, 0, indices)
    stale = MetaLearner(spec)
    stale.adapt(pre, keep=1)
    with pytest.raises(RuntimeError, match="not adapted"):
        stale.meta_update(post, 0, indices)
