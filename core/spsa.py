"""Multi-task weights tuned by SPSA (ALGORITHM.md, "Multi-task weights").

    F(w; L) = (1/T) sum_i ( L_i / w_i^2 + ln w_i^2 )
    alpha_n = alpha / n^alpha_decay,  beta_n = beta / n^beta_decay
    Delta:  y+ = F(w + beta_n D; L_n),     y- = F(w - beta_n D; L_n)
    Track:  y+ = F(w + beta_n D; L_{n-1}), y- = F(w - beta_n D; L_n)
    w <- w - alpha_n * D * (y+ - y-) / (2 beta_n),  then clip at min_weight,
    and every `normalize_every` epochs w <- w / ||w||_2.

One weight per meta-batch slot (tasks are resampled every epoch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


def weighted_meta_loss(weights: torch.Tensor, losses: torch.Tensor) -> torch.Tensor:
    w2 = weights**2
    return (losses / w2 + torch.log(w2)).mean()


@dataclass(frozen=True)
class SpsaConfig:
    variant: str  # "delta" or "track"
    warmup_epochs: int
    alpha: float
    alpha_decay: float
    beta: float
    beta_decay: float
    schedule: str  # "decaying" or "constant"
    normalize_every: int
    min_weight: float


@dataclass
class SpsaState:
    weights: torch.Tensor  # [T] float64
    previous_losses: torch.Tensor | None = None  # L_{n-1}, SPSA-Track only

    @classmethod
    def initial(cls, n_slots: int) -> SpsaState:
        return cls(torch.full((n_slots,), 1.0 / n_slots, dtype=torch.float64))


def step_sizes(n: int, config: SpsaConfig) -> tuple[float, float]:
    if config.schedule == "constant":
        return config.alpha, config.beta
    return config.alpha / n**config.alpha_decay, config.beta / n**config.beta_decay


def perturbation(seed: int, epoch: int, n_slots: int) -> torch.Tensor:
    """Delta_n in {-1, +1}^T, each sign a fair coin, a pure function of (seed, epoch)."""
    rng = np.random.default_rng([seed, epoch, 0x5B5A])
    return torch.from_numpy(rng.integers(0, 2, size=n_slots) * 2.0 - 1.0)


def spsa_delta_step(
    weights: torch.Tensor, losses: torch.Tensor, delta: torch.Tensor, alpha_n: float, beta_n: float
) -> torch.Tensor:
    y_plus = weighted_meta_loss(weights + beta_n * delta, losses)
    y_minus = weighted_meta_loss(weights - beta_n * delta, losses)
    return weights - alpha_n * delta * (y_plus - y_minus) / (2 * beta_n)


def spsa_track_step(
    weights: torch.Tensor,
    previous_losses: torch.Tensor,
    losses: torch.Tensor,
    delta: torch.Tensor,
    alpha_n: float,
    beta_n: float,
) -> torch.Tensor:
    y_plus = weighted_meta_loss(weights + beta_n * delta, previous_losses)
    y_minus = weighted_meta_loss(weights - beta_n * delta, losses)
    return weights - alpha_n * delta * (y_plus - y_minus) / (2 * beta_n)


def spsa_active(config: SpsaConfig, epoch: int) -> bool:
    return epoch >= config.warmup_epochs


def spsa_update(
    state: SpsaState, losses: torch.Tensor, epoch: int, seed: int, config: SpsaConfig
) -> SpsaState:
    """One epoch's weight update from the detached per-task losses L_n; no-op in warm-up."""
    if not spsa_active(config, epoch):
        return state
    losses = losses.detach().double()
    n = epoch + 1  # 1-based counter so that n^decay is defined at the first epoch
    alpha_n, beta_n = step_sizes(n, config)
    delta = perturbation(seed, epoch, losses.numel())
    if config.variant == "delta":
        weights = spsa_delta_step(state.weights, losses, delta, alpha_n, beta_n)
    elif state.previous_losses is None:
        return SpsaState(state.weights, losses)  # Track's first call only stores L_n
    else:
        weights = spsa_track_step(
            state.weights, state.previous_losses, losses, delta, alpha_n, beta_n
        )
    weights = weights.clamp(min=config.min_weight)
    if config.normalize_every and n % config.normalize_every == 0:
        weights = weights / weights.norm()
    return SpsaState(weights, losses if config.variant == "track" else None)
