import math

import torch

from core.weighting.rules import PaperRule, WeightingConfig, WeightState, update
from core.weighting.spsa import (
    SpsaConfig,
    perturbation,
    spsa_delta_step,
    spsa_track_step,
    step_sizes,
    weighted_meta_loss,
)


def config(**kw) -> SpsaConfig:
    values = dict(
        alpha=0.25,
        alpha_decay=1 / 6,
        beta=15.0,
        beta_decay=1 / 24,
        schedule="decaying",
        normalize_every=0,
        min_weight=0.1,
    )
    values.update(kw)
    return SpsaConfig(**values)


def spsa_update(
    state: WeightState,
    losses,
    epoch: int,
    seed: int,
    config: SpsaConfig,
    variant: str = "delta",
    warmup_epochs: int = 0,
):
    """The paper's rule: weights by slot, fed by the surrogate losses."""
    paper = WeightingConfig(
        rule=PaperRule(config),
        by="slot",
        entries=len(losses),
        signal="surrogate",
        update="spsa",
        variant=variant,
        warmup_epochs=warmup_epochs,
        permute=False,
        gain=0.5,
        prior_looks=1.0,
    )
    return update(paper, state, torch.arange(len(losses)), losses, epoch=epoch, seed=seed)


def F(w, L):
    return sum(l / wi**2 + math.log(wi**2) for wi, l in zip(w, L, strict=True)) / len(w)


def test_weighted_meta_loss_by_hand():
    w, L = torch.tensor([0.5, 2.0]), torch.tensor([1.0, 4.0])
    assert math.isclose(float(weighted_meta_loss(w, L)), F([0.5, 2.0], [1.0, 4.0]), rel_tol=1e-6)


def test_delta_step_matches_the_equation():
    w, L, d = [0.5, 0.8], [0.3, 0.7], [1.0, -1.0]
    a, b = 0.2, 0.1
    y_plus = F([0.5 + b, 0.8 - b], L)
    y_minus = F([0.5 - b, 0.8 + b], L)
    expected = [wi - a * di * (y_plus - y_minus) / (2 * b) for wi, di in zip(w, d, strict=True)]
    got = spsa_delta_step(
        torch.tensor(w, dtype=torch.float64),
        torch.tensor(L, dtype=torch.float64),
        torch.tensor(d, dtype=torch.float64),
        a,
        b,
    )
    assert torch.allclose(got, torch.tensor(expected, dtype=torch.float64))


def test_track_step_uses_previous_losses_for_the_plus_measurement():
    w, prev, L, d = [0.5, 0.8], [0.9, 0.1], [0.3, 0.7], [-1.0, -1.0]
    a, b = 0.2, 0.1
    y_plus = F([0.5 - b, 0.8 - b], prev)
    y_minus = F([0.5 + b, 0.8 + b], L)
    expected = [wi - a * di * (y_plus - y_minus) / (2 * b) for wi, di in zip(w, d, strict=True)]
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    assert torch.allclose(spsa_track_step(t(w), t(prev), t(L), t(d), a, b), t(expected))
    assert not torch.allclose(spsa_track_step(t(w), t(L), t(L), t(d), a, b), t(expected))


def test_step_sizes_follow_the_schedule():
    c = config()
    assert step_sizes(1, c) == (0.25, 15.0)
    alpha, beta = step_sizes(64, c)
    assert math.isclose(alpha, 0.25 / 64 ** (1 / 6)) and math.isclose(beta, 15.0 / 64 ** (1 / 24))
    assert step_sizes(64, config(schedule="constant")) == (0.25, 15.0)


def test_perturbation_is_plus_minus_one_and_reproducible():
    d = perturbation(seed=1, epoch=5, n_slots=200)
    assert set(d.tolist()) == {-1.0, 1.0} and torch.equal(d, perturbation(1, 5, 200))
    assert 60 < int((d > 0).sum()) < 140


def test_update_waits_for_warmup_and_track_first_only_stores():
    state = WeightState.unobserved(torch.full((4,), 0.25, dtype=torch.float64))
    losses = torch.tensor([0.1, 0.2, 0.3, 0.4])
    for variant in ("delta", "track"):
        same = spsa_update(state, losses, 9, 0, config(), variant, warmup_epochs=10)
        assert torch.equal(same.values, state.values) and same.previous_signal is None
        assert same.estimate.looks.tolist() == [1.0] * 4  # the warm-up's looks still count
    first = spsa_update(state, losses, 10, 0, config(), "track", warmup_epochs=10)
    assert torch.equal(first.values, state.values)
    assert torch.equal(first.previous_signal, losses.double())
    second = spsa_update(first, losses * 3, 11, 0, config(min_weight=1e-3), "track", 10)
    assert not torch.equal(second.values, state.values)
    assert torch.equal(second.previous_signal, (losses * 3).double())


def test_update_equals_one_delta_step_then_clips():
    state = WeightState.unobserved(torch.tensor([0.5, 0.12, 0.9], dtype=torch.float64))
    losses = torch.tensor([0.4, 0.01, 2.0], dtype=torch.float64)
    c = config(min_weight=0.1, alpha=0.05, beta=0.05)
    new = spsa_update(state, losses, epoch=0, seed=7, config=c)
    raw = spsa_delta_step(state.values, losses, perturbation(7, 0, 3), 0.05, 0.05)
    assert torch.allclose(new.values, raw.clamp(min=0.1))
    assert float(new.values.min()) >= 0.1


def test_normalisation_happens_only_when_due():
    state = WeightState.unobserved(torch.tensor([0.5, 0.6, 0.7], dtype=torch.float64))
    losses = torch.tensor([0.2, 0.3, 0.4], dtype=torch.float64)
    c = config(normalize_every=5, alpha=0.01, beta=0.01)
    not_due = spsa_update(state, losses, epoch=3, seed=0, config=c)  # n = 4
    due = spsa_update(state, losses, epoch=4, seed=0, config=c)  # n = 5
    assert abs(float(not_due.values.norm()) - 1.0) > 0.01
    assert math.isclose(float(due.values.norm()), 1.0, rel_tol=1e-12)


def test_weights_move_towards_the_stationary_point_w2_equals_L():
    # dF/dw_i = 2/w_i - 2 L_i / w_i^3 = 0  =>  w_i = sqrt(L_i) for fixed positive losses.
    losses = torch.tensor([0.25, 1.0, 0.49], dtype=torch.float64)
    target = losses.sqrt()
    c = config(alpha=0.02, beta=0.01, schedule="constant", min_weight=0.01)
    state = WeightState.unobserved(torch.tensor([1.5, 0.3, 1.2], dtype=torch.float64))
    start_error = float((state.values - target).abs().max())
    for epoch in range(3000):
        state = spsa_update(state, losses, epoch, seed=0, config=c)
    assert float((state.values - target).abs().max()) < 0.05 < start_error
