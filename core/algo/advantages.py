"""Returns, the linear feature baseline, GAE and advantage normalisation (docs/ALGORITHM.md).

All functions take [episodes, steps] tensors. Episodes are truncated at the horizon, never
terminated, and the value after the last step is taken as 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

Scaling = Literal["std", "variance"]


@dataclass(frozen=True)
class AdvantageConfig:
    discount: float  # gamma of the returns and of GAE
    gae_lambda: float
    scaling: Scaling | None  # how normalised advantages are scaled; None: not normalised


def discounted_returns(rewards: torch.Tensor, discount: float) -> torch.Tensor:
    """R_t = sum_{k >= t} discount^(k - t) r_k, per episode."""
    returns = torch.empty_like(rewards)
    running = torch.zeros_like(rewards[:, 0])
    for t in range(rewards.shape[1] - 1, -1, -1):
        running = rewards[:, t] + discount * running
        returns[:, t] = running
    return returns


def baseline_features(observations: torch.Tensor) -> torch.Tensor:
    """[clip(s,-10,10), clip(s,-10,10)^2, t/100, (t/100)^2, (t/100)^3, 1] per step."""
    n_episodes, horizon, _ = observations.shape
    obs = observations.clamp(-10.0, 10.0)
    t = (torch.arange(horizon, dtype=obs.dtype) / 100.0).expand(n_episodes, horizon)[..., None]
    return torch.cat([obs, obs**2, t, t**2, t**3, torch.ones_like(t)], dim=-1)


def fit_linear_baseline(
    observations: torch.Tensor, returns: torch.Tensor, reg: float = 1e-5, max_tries: int = 5
) -> torch.Tensor:
    """Ridge least squares of returns on the features; the ridge grows 10x on failure.

    Solves the regularised normal equations (F^T F + reg I) c = F^T R with `solve`, not
    `lstsq`: LAPACK's gelsy gives results that depend on where the arrays sit in memory,
    which made the same update differ between processes in its last bits.
    """
    features = baseline_features(observations.double()).reshape(-1, observations.shape[-1] * 2 + 4)
    targets = returns.double().reshape(-1)
    gram = features.T @ features
    rhs = features.T @ targets
    eye = torch.eye(gram.shape[0], dtype=gram.dtype)
    for _ in range(max_tries):
        try:
            coeffs: torch.Tensor | None = torch.linalg.solve(gram + reg * eye, rhs)
        except RuntimeError:  # singular even with the ridge
            coeffs = None
        if coeffs is not None and bool(torch.isfinite(coeffs).all()):
            return coeffs
        reg *= 10
    return torch.zeros_like(rhs)


def predict_baseline(coeffs: torch.Tensor, observations: torch.Tensor) -> torch.Tensor:
    return (baseline_features(observations.double()) @ coeffs).to(observations.dtype)


def gae(rewards: torch.Tensor, values: torch.Tensor, discount: float, lam: float) -> torch.Tensor:
    """A_t = sum_k (discount*lam)^k delta_{t+k}, delta_t = r_t + discount*V_{t+1} - V_t, V_H = 0."""
    next_values = torch.cat([values[:, 1:], torch.zeros_like(values[:, :1])], dim=1)
    deltas = rewards + discount * next_values - values
    return discounted_returns(deltas, discount * lam)


def normalize(
    advantages: torch.Tensor, scaling: Scaling = "std", eps: float = 1e-8
) -> torch.Tensor:
    """(A - mean) / (std + eps), or / (var + eps) as garage's and Meta-World+'s MAML-TRPO do.

    Dividing by the variance is not a normalisation (the result's std is 1/std(A)); it is
    offered because those baselines do it, so their numbers can be reproduced.
    """
    centred = advantages - advantages.mean()
    spread = advantages.std() if scaling == "std" else advantages.var()
    return centred / (spread + eps)


def compute_advantages(
    observations: torch.Tensor,
    rewards: torch.Tensor,
    config: AdvantageConfig,
) -> torch.Tensor:
    """Advantages of one task batch, with a baseline fitted on that same batch; normalised
    unless `config.scaling` is None."""
    returns = discounted_returns(rewards, config.discount)
    values = predict_baseline(fit_linear_baseline(observations, returns), observations)
    advantages = gae(rewards, values, config.discount, config.gae_lambda)
    return advantages if config.scaling is None else normalize(advantages, config.scaling)
