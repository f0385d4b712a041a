"""Every weighting arm in whole tiny runs: bit-identical to MAML before its warm-up ends, the
same update as MAML under uniform weights, and bit-exact when resumed."""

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
from tests.core.conftest import tiny_spec
from tests.core.test_weighting import ARMS, DELTA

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


WEIGHT_COLUMNS = {
    "spsa_weights",
    "relative_weights",
    "weight_signal",
    "weight_signal_corr",
    "weight_design_corr",
}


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
