"""The weightings: their equations, that they learn what they should, and what the paper's do."""

import math

import numpy as np
import torch

from core.envs.tasks import sample_train_tasks
from core.specs.model import ExperimentSpec
from core.weighting import rules

DELTA = "maml-spsa-delta"
ARMS = [
    dict(algorithm=DELTA),
    dict(algorithm="maml-spsa-track"),
    dict(algorithm=DELTA, weighting=dict(kind="uncertainty", by="task")),
    dict(algorithm=DELTA, weighting=dict(kind="tilted", by="task", signal="return-gap")),
    dict(algorithm=DELTA, weighting=dict(kind="tilted", signal="failure-rate", permute=True)),
]
ARMS.append(dict(algorithm=DELTA, weighting=dict(kind="tilted", update="gradient")))


def config(**weights) -> rules.WeightingConfig:
    """maml-spsa-delta's weighting on reach-v3, with these fields of the weighting."""
    spec = ExperimentSpec(task="reach-v3", algorithm=DELTA, weighting=weights)
    return spec.weighting_config()


def simulate(cfg: rules.WeightingConfig, difficulty: torch.Tensor, epochs: int):
    """Weight updates fed by a noisy synthetic difficulty of each of the 50 train tasks."""
    rng = np.random.default_rng(123)
    state = rules.initial_state(cfg, 10)
    for epoch in range(epochs):
        tasks = [t.index for t in sample_train_tasks("reach-v3", 10, 0, epoch)]
        noisy = difficulty[tasks] + 0.05 * torch.from_numpy(rng.standard_normal(10))
        index = rules.entries(cfg, 10, tasks)
        state = rules.update(cfg, state, index, noisy, epoch=epoch, seed=0)
    return state.values


def test_new_weightings_learn_their_optimum_and_the_papers_do_not():
    difficulty = torch.from_numpy(np.random.default_rng(5).uniform(0.05, 1.0, 50))
    common = dict(by="task", warmup_epochs=0)
    # uncertainty: s* = ln l, so p ~ 1/l (easy tasks up); tilted: eta* = l / tau (hard up).
    s = simulate(config(kind="uncertainty", **common), difficulty, 1000)
    assert rules.correlation(s, difficulty.log().clamp(math.log(1e-2), 0)) > 0.9
    eta = simulate(config(kind="tilted", **common), difficulty, 1000)
    assert rules.correlation(eta, (difficulty / 0.25).clamp(-4, 4)) > 0.9
    # The paper's F has its optimum at w^2 = l too, but from w = 0.1 with beta_n ~ 13 the
    # weights hardly move and follow the perturbation signs, not the difficulties.
    w = simulate(config(**common), difficulty, 1000)
    assert abs(rules.correlation(w, difficulty.sqrt())) < 0.5
    p = config(**common).rule.relative(w)
    assert float(p.max() - p.min()) < 0.1


def test_objectives_measurements_and_relative_weights_by_hand():
    losses = torch.tensor([0.2, -0.4, 1.0], dtype=torch.float64)
    x = torch.tensor([-1.0, 0.0, 0.5], dtype=torch.float64)
    e = torch.exp(torch.tensor([1.0, 0.0, -0.5], dtype=torch.float64))
    p_unc = e / e.sum()
    unc = config(kind="uncertainty")
    assert torch.isclose(unc.rule.objective(x, losses), (p_unc * losses).sum())
    assert torch.allclose(unc.rule.relative(x), 3 * p_unc)
    l = torch.tensor([0.3, 0.6, 0.9], dtype=torch.float64)
    expected = float((l * torch.exp(-x) + x).mean())
    assert math.isclose(float(unc.rule.measure(x, l)), expected, rel_tol=1e-12)
    tilted = config(kind="tilted", temperature=0.5)
    expected = float((0.5 * x**2 / 2 - x * l).mean())
    assert math.isclose(float(tilted.rule.measure(x, l)), expected, rel_tol=1e-12)
    w = torch.tensor([0.5, 1.0, 2.0], dtype=torch.float64)
    inverse = w**-2
    assert torch.allclose(config().rule.relative(w), inverse / inverse.mean())


def test_only_the_sampled_tasks_move_and_clips_hold():
    cfg = config(kind="tilted", by="task", warmup_epochs=0, gain=50.0)
    state = rules.initial_state(cfg, 3)
    index = torch.tensor([4, 17, 30])
    new = rules.update(cfg, state, index, torch.tensor([0.9, 0.1, 0.5]), epoch=0, seed=0)
    moved = set(torch.nonzero(new.values != state.values).flatten().tolist())
    assert moved and moved <= {4, 17, 30}
    assert float(new.values.abs().max()) <= 4.0
    unc = config(kind="uncertainty", by="task", warmup_epochs=0, gain=50.0)
    new = rules.update(unc, rules.initial_state(unc, 3), index, torch.zeros(3), epoch=0, seed=0)
    assert float(new.values.min()) >= math.log(1e-2) and float(new.values.max()) <= 0.0


def test_the_permutation_control_shuffles_what_is_applied_not_what_is_learned():
    cfg = config(kind="tilted", permute=True)
    state = rules.WeightState.unobserved(torch.arange(10, dtype=torch.float64))
    index = torch.arange(10)
    applied = [rules.applied_values(cfg, state, index, seed=0, epoch=epoch) for epoch in range(5)]
    assert all(sorted(a.tolist()) == list(range(10)) for a in applied)
    assert len({tuple(a.tolist()) for a in applied}) == 5
    plain = config(kind="tilted")
    assert torch.equal(rules.applied_values(plain, state, index, seed=0, epoch=3), state.values)


def test_signals():
    surrogate = torch.tensor([0.1, -0.2])
    returns, success = torch.tensor([500.0, 2500.0]), torch.tensor([0.0, 0.8])
    gap = rules.task_signal(config(signal="return-gap"), surrogate, returns, success, 500)
    assert torch.allclose(gap, torch.tensor([0.9, 0.5], dtype=torch.float64))
    fail = rules.task_signal(config(signal="failure-rate"), surrogate, returns, success, 500)
    assert torch.allclose(fail, torch.tensor([1.0, 0.2], dtype=torch.float64))
    paper = rules.task_signal(config(), surrogate, returns, success, 500)
    assert torch.equal(paper, surrogate.double())


def test_kl_follows_the_log_prob_reduction():
    from core.algo.policy import PolicyConfig, init_params, kl_divergence

    summed, averaged = PolicyConfig((8,)), PolicyConfig((8,), log_prob_reduction="mean")
    old, new = init_params(summed, 0), init_params(summed, 1)
    obs = torch.randn(5, 39)
    kl_sum = kl_divergence(summed, old, new, obs)
    assert torch.allclose(kl_divergence(averaged, old, new, obs), kl_sum / 4)
