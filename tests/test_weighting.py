"""The weightings: their equations, that they learn what they should, and what the paper's do."""

import math

import numpy as np
import pytest
import torch

from core.algo.policy import flatten
from core.algo.sampling import EpisodeBatch, Phase
from core.envs.tasks import sample_train_tasks
from core.run.experiment import adapt_and_sample, local_sampler, run_epochs, run_in_process
from core.run.learner import MetaLearner
from core.run.metrics import CSV_COLUMNS, TIMING_COLUMNS
from core.specs.model import ExperimentSpec
from core.weighting import rules
from tests.conftest import tiny_spec

DELTA = "maml-spsa-delta"
ARMS = [
    dict(algorithm=DELTA),
    dict(algorithm="maml-spsa-track"),
    dict(algorithm=DELTA, weighting=dict(kind="uncertainty", by="task")),
    dict(algorithm=DELTA, weighting=dict(kind="tilted", by="task", signal="return-gap")),
    dict(algorithm=DELTA, weighting=dict(kind="tilted", signal="failure-rate", permute=True)),
]
# The exact-gradient and direct updates; the direct one applies no x of its own, so the
# tests that set x by hand leave it out.
DIRECT_ARMS = [
    dict(
        algorithm=DELTA,
        weighting=dict(kind="uncertainty", by="task", signal="return-gap", update="direct"),
    ),
    dict(
        algorithm=DELTA,
        weighting=dict(kind="tilted", signal="return-gap", permute=True, update="direct"),
    ),
]
ARMS.append(dict(algorithm=DELTA, weighting=dict(kind="tilted", update="gradient")))
WEIGHT_COLUMNS = {
    "spsa_weights",
    "relative_weights",
    "weight_signal",
    "weight_signal_corr",
    "weight_design_corr",
}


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


def with_warmup(arm: dict, epochs: int) -> dict:
    """The arm, its weights acting after `epochs` epochs."""
    return {**arm, "weighting": {**arm.get("weighting", {}), "warmup_epochs": epochs}}


def without(rows, columns):
    return [{k: v for k, v in r.to_row().items() if k not in columns} for r in rows]


def test_every_arm_is_bit_identical_to_maml_before_its_warmup_ends():
    fields = dict(epochs=2, final_test_tasks=2)
    maml = without(list(run_in_process(tiny_spec(**fields))), TIMING_COLUMNS | WEIGHT_COLUMNS)
    for arm in ARMS + DIRECT_ARMS:
        rows = list(run_in_process(tiny_spec(**fields, **with_warmup(arm, 2))))
        assert without(rows, TIMING_COLUMNS | WEIGHT_COLUMNS) == maml, arm
        assert all(r.relative_weights is not None for r in rows)
    assert maml[-1]["final_test_success"] is not None and maml[0]["final_test_success"] is None


def one_batch(spec: ExperimentSpec) -> tuple[list[EpisodeBatch], list[EpisodeBatch], list[int]]:
    refs = sample_train_tasks(spec.task, spec.meta_batch_size, spec.seed, 0)
    phases = (Phase.TRAIN_PRE, Phase.TRAIN_POST)
    pre, post = adapt_and_sample(spec, local_sampler(spec), MetaLearner(spec), refs, 0, phases)
    return pre, post, [r.index for r in refs]


def update_step(spec: ExperimentSpec, batch, weights: torch.Tensor | None = None) -> torch.Tensor:
    learner = MetaLearner(spec)
    if weights is not None:
        learner.weights = rules.WeightState.unobserved(weights)
    before = flatten(learner.theta)
    pre, post, tasks = batch
    learner.meta_update(post, 0, tasks, pre=pre)
    return flatten(learner.theta) - before


@pytest.mark.parametrize("arm", ARMS)
def test_uniform_weights_make_the_same_meta_update_as_maml(arm):
    spec = tiny_spec(meta_batch_size=3)
    batch = one_batch(spec)
    maml = update_step(spec, batch)
    weighted = update_step(tiny_spec(meta_batch_size=3, **arm), batch)
    gap = float((weighted - maml).norm() / maml.norm())
    weights = arm.get("weighting", {})
    if weights.get("kind", "paper") == "paper":
        # J = (1/w^2) mean(L) + const: the step is the same once TRPO normalises it; what is
        # left is float32 rounding of the 9x larger gradient, amplified by CG on the Fisher:
        # 0.0028 with MKL's default branch on an AMD AVX2 host, 0.0129 with the pinned one
        # (MKL_CBWR=AVX2, core/__init__.py). Skewed weights move it by more than 0.05.
        assert gap < 3e-2
    else:
        assert gap < 1e-5  # softmax weights sum to 1: J is mean(L) up to rounding
    # Non-uniform weights do change the step, by far more than that.
    paper = weights.get("kind", "paper") == "paper"
    skewed = torch.tensor([0.1, 0.2, 0.4] if paper else [-2.0, 0.0, 1.0])
    if weights.get("by") == "task":
        skewed = torch.zeros(50).index_put_((torch.tensor(batch[2]),), skewed)
    moved = update_step(tiny_spec(meta_batch_size=3, **arm), batch, skewed.double())
    assert float((moved - maml).norm() / maml.norm()) > 0.05


def test_the_paper_preset_moves_theta_by_a_millionth_of_the_trust_region():
    def kls(**fields) -> list[float]:
        rows = run_in_process(tiny_spec(epochs=2, final_test_tasks=0, eval_every=0, **fields))
        return [r.mean_kl for r in rows if r.ls_step >= 0]

    paper, standard = kls(preset="paper", hidden_sizes=[16]), kls(hidden_sizes=[16])
    assert paper and standard, "the line search accepted no step"
    # meta_lr = 1e-3 scales the step d and the KL is quadratic in it: ~1e-6 x max_kl = 1e-8,
    # which float32 cannot even resolve (it reads 0 or +-1.5e-8); standard moves ~max_kl.
    assert all(abs(kl) < 1e-7 for kl in paper), paper
    assert all(kl > 1e-4 for kl in standard), standard


@pytest.mark.parametrize("arm", ARMS + DIRECT_ARMS)
def test_resuming_from_a_checkpoint_is_bit_exact_for_every_arm(arm):
    spec = tiny_spec(epochs=4, meta_batch_size=3, final_test_tasks=2, **with_warmup(arm, 1))
    straight = list(run_in_process(spec))
    learner = MetaLearner(spec)
    first = list(run_epochs(spec.model_copy(update={"epochs": 2}), local_sampler(spec), learner))
    resumed = MetaLearner(spec)
    resumed.load_state_dict(learner.state_dict())
    rest = list(run_epochs(spec, local_sampler(spec), resumed, start_epoch=2))
    # The 2-epoch run ends with a final meta-test: its columns are the one difference.
    final = {c for c in CSV_COLUMNS if c.startswith("final_test_")}
    assert without(straight[:2], TIMING_COLUMNS | final) == without(first, TIMING_COLUMNS | final)
    assert without(straight[2:], TIMING_COLUMNS) == without(rest, TIMING_COLUMNS)
    assert straight[-1].spsa_weights != straight[1].spsa_weights


def test_kl_follows_the_log_prob_reduction():
    from core.algo.policy import PolicyConfig, init_params, kl_divergence

    summed, averaged = PolicyConfig((8,)), PolicyConfig((8,), log_prob_reduction="mean")
    old, new = init_params(summed, 0), init_params(summed, 1)
    obs = torch.randn(5, 39)
    kl_sum = kl_divergence(summed, old, new, obs)
    assert torch.allclose(kl_divergence(averaged, old, new, obs), kl_sum / 4)
