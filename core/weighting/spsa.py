"""The paper's multi-task weights and their SPSA step (docs/ALGORITHM.md, "Multi-task weights").

    F(w; L) = (1/T) sum_i ( L_i / w_i^2 + ln w_i^2 )
    alpha_n = alpha / n^alpha_decay,  beta_n = beta / n^beta_decay
    Delta:  y+ = F(w + beta_n D; L_n),     y- = F(w - beta_n D; L_n)
    Track:  y+ = F(w + beta_n D; L_{n-1}), y- = F(w - beta_n D; L_n)
    w <- w - alpha_n * D * (y+ - y-) / (2 beta_n),  then clip at min_weight,
    and every `normalize_every` epochs w <- w / ||w||_2.

`core.weighting.rules` applies these steps (and those of the other weightings) to the weights of
the epoch's tasks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch

from core import streams

Measurement = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # M(x; signal)


def weighted_meta_loss(weights: torch.Tensor, losses: torch.Tensor) -> torch.Tensor:
    """F(w; L), the paper's uncertainty-weighted multi-task loss."""
    w2 = weights**2
    return (losses / w2 + torch.log(w2)).mean()


Variant = Literal["delta", "track"]
Schedule = Literal["decaying", "constant"]


@dataclass(frozen=True)
class SpsaConfig:
    """The paper's gains, schedule, clip and norm."""

    alpha: float
    alpha_decay: float
    beta: float
    beta_decay: float
    schedule: Schedule
    normalize_every: int
    min_weight: float


def step_sizes(n: int, config: SpsaConfig) -> tuple[float, float]:
    """(alpha_n, beta_n) at the 1-based SPSA counter n."""
    if config.schedule == "constant":
        return config.alpha, config.beta
    return config.alpha / n**config.alpha_decay, config.beta / n**config.beta_decay


def perturbation(seed: int, epoch: int, n_slots: int) -> torch.Tensor:
    """Delta_n in {-1, +1}^T, each sign a fair coin, a pure function of (seed, epoch)."""
    rng = streams.spsa_perturbation(seed, epoch)
    return torch.from_numpy(rng.integers(0, 2, size=n_slots) * 2.0 - 1.0)


def spsa_step(
    measure: Measurement,
    x: torch.Tensor,
    signal_plus: torch.Tensor,
    signal_minus: torch.Tensor,
    delta: torch.Tensor,
    gain: float,
    scale: float,
) -> torch.Tensor:
    """x - a D (M(x + c D; l+) - M(x - c D; l-)) / (2c): one two-sided SPSA step."""
    y_plus = measure(x + scale * delta, signal_plus)
    y_minus = measure(x - scale * delta, signal_minus)
    return x - gain * delta * (y_plus - y_minus) / (2 * scale)


def spsa_delta_step(
    weights: torch.Tensor, losses: torch.Tensor, delta: torch.Tensor, alpha_n: float, beta_n: float
) -> torch.Tensor:
    return spsa_step(weighted_meta_loss, weights, losses, losses, delta, alpha_n, beta_n)


def spsa_track_step(
    weights: torch.Tensor,
    previous_losses: torch.Tensor,
    losses: torch.Tensor,
    delta: torch.Tensor,
    alpha_n: float,
    beta_n: float,
) -> torch.Tensor:
    return spsa_step(weighted_meta_loss, weights, previous_losses, losses, delta, alpha_n, beta_n)
