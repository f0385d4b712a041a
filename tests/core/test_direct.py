"""The direct update: weights that apply their design, on a simulation shaped like reach-v3."""

from dataclasses import replace

import numpy as np
import torch

from core.envs.tasks import sample_train_tasks
from core.specs.model import ExperimentSpec
from core.weighting import rules

# Measured on reach-v3 (results/reach-v3-2e6, epochs 2-19): the return gap's level falls as
# the policy learns, tasks differ with sd ~0.07 about it, and one draw repeats with r ~0.4,
# so a look's own noise has sd ~0.07 * sqrt(1.5).
TASK_SD, LOOK_SD = 0.07, 0.086
EPOCHS = 60  # 10 tasks an epoch over 50: 12 looks per task


def direct(**fields) -> rules.WeightingConfig:
    weights = {"by": "task", "signal": "return-gap", "update": "direct", "warmup_epochs": 0}
    spec = ExperimentSpec(
        task="reach-v3", algorithm="maml-spsa-delta", weighting={**weights, **fields}
    )
    return spec.weighting_config()


def simulate(config: rules.WeightingConfig, difficulty: torch.Tensor, seed: int):
    """(state, [(applied relative weights, the true optimum's, on the batch) per epoch])."""
    rng = np.random.default_rng(seed)
    state = rules.initial_state(config, 10)
    epochs = []
    for epoch in range(EPOCHS):
        tasks = [t.index for t in sample_train_tasks("reach-v3", 10, seed, epoch)]
        index = rules.entries(config, 10, tasks)
        level = 0.6 - 0.4 * epoch / EPOCHS  # the policy learns: every task gets easier
        truth = level + difficulty
        applied = rules.applied_values(config, state, index, seed=seed, epoch=epoch)
        designed_on_truth = config.rule.relative(config.rule.optimum(truth[index]))
        epochs.append((config.rule.relative(applied), designed_on_truth))
        look = truth[index] + LOOK_SD * torch.from_numpy(rng.standard_normal(10))
        state = rules.update(config, state, index, look, epoch=epoch, seed=seed)
    return state, epochs


def test_the_direct_weights_reach_the_optimum_at_the_true_difficulties_in_a_dozen_looks():
    """The estimate's own ceiling at r = 0.4 a look is sqrt(12 * 0.4 / (1 + 11 * 0.4)) = 0.94.
    Uncertainty's 1/l magnifies the errors of the easiest tasks' estimates, so it gets less
    near its optimum from the same estimate (docs/ALGORITHM.md, 'The direct update')."""
    floor = {"tilted": (0.9, 0.85), "uncertainty": (0.8, 0.6)}  # mean over seeds, each seed
    for kind, fields in (("tilted", dict(temperature=0.25)), ("uncertainty", {})):
        config = direct(kind=kind, **fields)
        rs = []
        for seed in range(5):
            difficulty = TASK_SD * torch.from_numpy(np.random.default_rng(seed).standard_normal(50))
            state, _ = simulate(config, difficulty, seed)
            assert 11 <= float(state.estimate.looks.mean()) <= 13
            learned = rules.designed_weights(config, state.estimate, torch.arange(50))
            level = 0.6 - 0.4 * (EPOCHS - 1) / EPOCHS
            truth = config.rule.relative(config.rule.optimum(level + difficulty))
            rs.append(rules.correlation(learned, truth))
        mean, each = floor[kind]
        assert np.mean(rs) >= mean and min(rs) >= each, (kind, rs)


def test_the_permuted_control_applies_the_same_weights_with_no_task_in_them():
    difficulty = TASK_SD * torch.from_numpy(np.random.default_rng(7).standard_normal(50))
    by_arm = {}
    for permute in (False, True):
        config = direct(kind="tilted", temperature=0.25, permute=permute)
        _, epochs = simulate(config, difficulty, 7)
        late = epochs[EPOCHS // 2 :]  # each task has had ~5 looks
        rs = [rules.correlation(applied, truth) for applied, truth in late]
        spread = [float(applied.max() / applied.min()) for applied, _ in late]
        by_arm[permute] = (float(np.mean(rs)), float(np.median(spread)))
    (r_direct, spread_direct), (r_permuted, spread_permuted) = by_arm[False], by_arm[True]
    assert r_direct > 0.6 and abs(r_permuted) < 0.15, by_arm
    assert spread_permuted == spread_direct  # the same weights, shuffled


def test_an_estimate_pulls_a_task_with_few_looks_toward_the_average():
    config = direct(kind="tilted", prior_looks=2.0)
    config = replace(config, entries=4)
    state = rules.initial_state(config, 2)
    state = rules.update(
        config, state, torch.tensor([0, 1]), torch.tensor([0.5, 0.3]), epoch=0, seed=0
    )
    # Centred looks +0.1 and -0.1, each shrunk by 1 / (1 + 2); the level is the batch's 0.4.
    expected = torch.tensor([0.4 + 0.1 / 3, 0.4 - 0.1 / 3, 0.4, 0.4], dtype=torch.float64)
    assert torch.allclose(state.values, expected)
    never = direct(kind="tilted", prior_looks=0.0)
    never = replace(never, entries=4)
    fresh = rules.estimated_signal(never, rules.initial_state(never, 2).estimate)
    assert torch.equal(fresh, torch.zeros(4, dtype=torch.float64))  # no look: no NaN


def test_the_gradient_update_steps_along_ms_exact_gradient():
    for kind, expected in (
        # tilted: grad = (tau eta - l) / B at eta = 0, so eta = a l / B = 0.5 l / 2
        ("tilted", [0.05, 0.1]),
        # uncertainty: grad = (1 - l e^-s) / B at s = 0, so s = -a (1 - l) / B, then s <= 0
        ("uncertainty", [-0.2, -0.15]),
        # the paper's F at w = 1/2 (1 / slots): grad = (2 / w - 2 l / w^3) / B = 0.4, -1.2
        ("paper", [0.3, 1.1]),
    ):
        spec = ExperimentSpec(
            task="reach-v3",
            algorithm="maml-spsa-delta",
            weighting={"kind": kind, "by": "task", "update": "gradient", "warmup_epochs": 0},
        )
        config = replace(spec.weighting_config(), entries=3)
        state = rules.initial_state(config, 2)
        signal = torch.tensor([0.2, 0.4], dtype=torch.float64)
        state = rules.update(config, state, torch.tensor([0, 2]), signal, epoch=0, seed=0)
        untouched = 0.5 if kind == "paper" else 0.0
        expected = torch.tensor([expected[0], untouched, expected[1]]).double()
        assert torch.allclose(state.values, expected)
