import torch

from core.algo.advantages import (
    AdvantageConfig,
    baseline_features,
    compute_advantages,
    discounted_returns,
    fit_linear_baseline,
    gae,
    normalize,
    predict_baseline,
)


def test_discounted_returns_by_hand():
    rewards = torch.tensor([[1.0, 2.0, 3.0]])
    # R2 = 3, R1 = 2 + 0.5*3 = 3.5, R0 = 1 + 0.5*3.5 = 2.75
    assert torch.allclose(discounted_returns(rewards, 0.5), torch.tensor([[2.75, 3.5, 3.0]]))


def test_gae_by_hand_with_zero_value_after_the_truncated_last_step():
    rewards = torch.tensor([[1.0, 0.0, 2.0]])
    values = torch.tensor([[0.5, 1.0, 1.5]])
    g, lam = 0.9, 0.5
    d2 = 2.0 + g * 0.0 - 1.5  # the value after the last step is 0
    d1 = 0.0 + g * 1.5 - 1.0
    d0 = 1.0 + g * 1.0 - 0.5
    expected = torch.tensor([[d0 + g * lam * (d1 + g * lam * d2), d1 + g * lam * d2, d2]])
    assert torch.allclose(gae(rewards, values, g, lam), expected)


def test_gae_with_lambda_one_is_returns_minus_values():
    rewards, values = torch.rand(3, 7), torch.rand(3, 7)
    assert torch.allclose(
        gae(rewards, values, 0.99, 1.0), discounted_returns(rewards, 0.99) - values, atol=1e-6
    )


def test_baseline_features_by_hand():
    obs = torch.tensor([[[20.0, -1.0], [0.5, -30.0]]])  # one episode, two steps, obs_dim 2
    f = baseline_features(obs)
    assert f.shape == (1, 2, 2 * 2 + 4)
    assert torch.allclose(f[0, 0], torch.tensor([10.0, -1.0, 100.0, 1.0, 0.0, 0.0, 0.0, 1.0]))
    assert torch.allclose(f[0, 1], torch.tensor([0.5, -10.0, 0.25, 100.0, 0.01, 1e-4, 1e-6, 1.0]))


def test_linear_baseline_recovers_returns_that_are_linear_in_the_features():
    torch.manual_seed(0)
    obs = torch.randn(4, 30, 3, dtype=torch.float64)
    coeffs = torch.randn(3 * 2 + 4, dtype=torch.float64)
    returns = baseline_features(obs) @ coeffs
    fitted = fit_linear_baseline(obs, returns)
    # The ridge (1e-5) biases the fit a little; the error stays far below the signal.
    assert torch.allclose(predict_baseline(fitted, obs), returns, atol=1e-3)
    assert not torch.allclose(predict_baseline(torch.zeros_like(fitted), obs), returns, atol=1e-1)


def test_normalised_advantages_have_zero_mean_unit_std():
    torch.manual_seed(1)
    adv = compute_advantages(
        torch.randn(3, 20, 5), torch.rand(3, 20), AdvantageConfig(0.99, 1.0, "std")
    )
    assert abs(float(adv.mean())) < 1e-5 and abs(float(adv.std()) - 1.0) < 1e-4
    raw = compute_advantages(
        torch.randn(3, 20, 5), torch.rand(3, 20), AdvantageConfig(0.99, 1.0, None)
    )
    assert abs(float(raw.std()) - 1.0) > 1e-3
    assert torch.allclose(
        normalize(torch.tensor([1.0, 3.0])), torch.tensor([-0.7071, 0.7071]), atol=1e-4
    )


def test_variance_scaling_divides_the_centred_advantages_by_their_variance():
    # [1, 3, 8]: mean 4, unbiased variance ((-3)^2 + (-1)^2 + 4^2) / 2 = 13.
    adv = torch.tensor([1.0, 3.0, 8.0], dtype=torch.float64)
    expected = torch.tensor([-3.0, -1.0, 4.0], dtype=torch.float64) / (13.0 + 1e-8)
    assert torch.allclose(normalize(adv, "variance"), expected, rtol=1e-12)
    assert not torch.allclose(normalize(adv, "std"), expected)
