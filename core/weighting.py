"""Multi-task weights of the meta-objective, tuned by SPSA (docs/ALGORITHM.md, "Weightings").

A weighting keeps a parameter vector x: one entry per meta-batch slot (the paper) or one per
ML1 train task. For the entries x_B of the epoch's B tasks it defines the meta-objective J
from the per-task surrogate losses L_i, the relative weights r_i it applies (mean 1; logged),
and the measurement M(x_B; l) of a per-task signal l that SPSA minimises:

  paper        x = w          J = (1/B) sum_i (L_i / w_i^2 + ln w_i^2)     r ~ w^-2
               M = F(w; l)    alpha_n, beta_n decaying; w >= min_weight; ||w|| = 1 every N
  uncertainty  x = s = ln w^2 J = sum_i p_i L_i,  p = softmax(-s_B)        r = B p
               M = (1/B) sum_i (l_i e^-s_i + s_i)   optimum s_i = ln l_i: p ~ 1/l (easy up)
               s in [ln floor, 0]; constant gain a, perturbation c
  tilted       x = eta        J = sum_i p_i L_i,  p = softmax(eta_B)       r = B p
               M = (1/B) sum_i (tau eta_i^2 / 2 - eta_i l_i)   optimum eta_i = l_i / tau:
               p ~ exp(l / tau) (hard up); eta in [-clip, clip]

SPSA, each epoch after the warm-up, on the batch's entries only:
    x_B <- clip(x_B - a_n D (M(x_B + c_n D; l+) - M(x_B - c_n D; l_n)) / (2 c_n))
with l+ = l_n (Delta) or l_{n-1} (Track, slot weights only).

Why the new two: TRPO normalises its step to the trust region, so scaling J by a common
factor changes nothing. The paper's J with uniform w is (1/w^2) mean(L) plus a constant,
i.e. maml; only *relative* weights can act. The softmax objectives are scale-free by
construction and start uniform (x = 0), so before the weights move they equal maml too.
The permutation control applies a random permutation of the same x_B each epoch (the update
still sees the true assignment): equal weights in distribution, no task information.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch

from core import streams
from core.spsa import SpsaConfig, perturbation, spsa_step, step_sizes, weighted_meta_loss

MAX_STEP_REWARD = 10.0  # Meta-World's rewards lie in [0, 10] per step


Kind = Literal["paper", "uncertainty", "tilted"]
WeightsBy = Literal["slot", "task"]
Signal = Literal["surrogate", "return-gap", "failure-rate"]


@dataclass(frozen=True)
class WeightingConfig:
    kind: Kind
    by: WeightsBy
    signal: Signal
    permute: bool
    spsa: SpsaConfig  # Delta or Track, warm-up, and the paper's schedule, clip and norm
    gain: float  # a, uncertainty and tilted
    perturbation: float  # c, uncertainty and tilted
    temperature: float  # tau, tilted
    tilt_clip: float
    floor: float  # w^2 floor, uncertainty


@dataclass
class WeightState:
    values: torch.Tensor  # [slots or tasks] float64: w, s or eta
    previous_signal: torch.Tensor | None = None  # l_{n-1}, Track only


def initial_state(config: WeightingConfig, n_slots: int, n_tasks: int) -> WeightState:
    """w = 1/T (the paper), s = 0 or eta = 0 (uniform softmax)."""
    size = n_tasks if config.by == "task" else n_slots
    start = 1.0 / n_slots if config.kind == "paper" else 0.0
    return WeightState(torch.full((size,), start, dtype=torch.float64))


def is_active(config: WeightingConfig, epoch: int) -> bool:
    return epoch >= config.spsa.warmup_epochs


def entries(config: WeightingConfig, slots: int, task_indices: list[int]) -> torch.Tensor:
    """Which entries of x the epoch's slots use."""
    return torch.tensor(task_indices if config.by == "task" else range(slots), dtype=torch.long)


def applied_values(
    config: WeightingConfig, state: WeightState, index: torch.Tensor, seed: int, epoch: int
) -> torch.Tensor:
    """x_B as the objective uses it: permuted each epoch under the control."""
    values = state.values[index]
    if config.permute:
        order = streams.weight_permutation(seed, epoch).permutation(len(values))
        values = values[torch.from_numpy(order)]
    return values


def softmax_weights(config: WeightingConfig, values: torch.Tensor) -> torch.Tensor:
    return torch.softmax(-values if config.kind == "uncertainty" else values, dim=0)


def objective(config: WeightingConfig, values: torch.Tensor, losses: torch.Tensor) -> torch.Tensor:
    """J from the per-task surrogate losses L_i and the applied entries x_B."""
    values = values.to(losses.dtype)
    if config.kind == "paper":
        return weighted_meta_loss(values, losses)
    return (softmax_weights(config, values) * losses).sum()


def relative_weights(config: WeightingConfig, values: torch.Tensor) -> torch.Tensor:
    """The weight each task's L_i gets in J, relative to a uniform mean (mean 1)."""
    if config.kind == "paper":
        inverse = values.double() ** -2
        return inverse / inverse.mean()
    return len(values) * softmax_weights(config, values.double())


def measure(config: WeightingConfig, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
    """M(x_B; l), the function SPSA minimises."""
    if config.kind == "paper":
        return weighted_meta_loss(values, signal)
    if config.kind == "uncertainty":
        return (signal * torch.exp(-values) + values).mean()
    return (config.temperature * values**2 / 2 - values * signal).mean()


def gains(config: WeightingConfig, n: int) -> tuple[float, float]:
    """(a_n, c_n) at the 1-based counter n."""
    if config.kind == "paper":
        return step_sizes(n, config.spsa)
    return config.gain, config.perturbation


def clip(config: WeightingConfig, values: torch.Tensor) -> torch.Tensor:
    if config.kind == "paper":
        return values.clamp(min=config.spsa.min_weight)
    if config.kind == "uncertainty":
        return values.clamp(math.log(config.floor), 0.0)
    return values.clamp(-config.tilt_clip, config.tilt_clip)


def task_signal(
    config: WeightingConfig,
    surrogate: torch.Tensor,
    post_returns: torch.Tensor,
    post_success: torch.Tensor,
    max_episode_steps: int,
) -> torch.Tensor:
    """l_i: the surrogate L_i at the accepted theta (the paper), 1 - R'_i / R_max, or 1 - S'_i."""
    if config.signal == "surrogate":
        return surrogate.detach().double()
    if config.signal == "return-gap":
        return 1.0 - post_returns.double() / (MAX_STEP_REWARD * max_episode_steps)
    return 1.0 - post_success.double()


def update(
    config: WeightingConfig,
    state: WeightState,
    index: torch.Tensor,
    signal: torch.Tensor,
    epoch: int,
    seed: int,
) -> WeightState:
    """One SPSA step on the entries x_B of the epoch's tasks; a no-op during the warm-up."""
    if not is_active(config, epoch):
        return state
    signal = signal.detach().double()
    track = config.spsa.variant == "track"
    if track and state.previous_signal is None:
        return WeightState(state.values, signal)  # Track's first call only stores l_n
    n = epoch + 1  # 1-based counter so that n^decay is defined at the first epoch
    a_n, c_n = gains(config, n)
    delta = perturbation(seed, epoch, len(index))
    plus = state.previous_signal if track else signal
    assert plus is not None
    stepped = spsa_step(
        lambda x, s: measure(config, x, s), state.values[index], plus, signal, delta, a_n, c_n
    )
    values = state.values.clone()
    values[index] = clip(config, stepped)
    every = config.spsa.normalize_every
    if config.kind == "paper" and every and n % every == 0:
        values = values / values.norm()
    return WeightState(values, signal if track else None)


def correlation(x: torch.Tensor, y: torch.Tensor) -> float | None:
    """Pearson's r of two vectors; None where either is constant."""
    x, y = x.double() - x.double().mean(), y.double() - y.double().mean()
    denominator = float(x.norm() * y.norm())
    return None if denominator < 1e-15 else float(x @ y) / denominator
