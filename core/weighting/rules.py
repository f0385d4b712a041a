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
with l+ = l_n (Delta) or l_{n-1} (Track, slot weights only). Two other updates
(`weight_update`, with Delta):

    gradient   x_B <- clip(x_B - a grad_x M(x_B; l_n))     M is closed-form: no perturbation
    direct     x_B  = clip(argmin_x M(x; lhat_B))          the weighting's optimum, applied
               lhat_i = m + z_i,  z_i = sum of task i's looks (l_i - m) / (n_i + k)
               m = mean_B l - mean_B z                     the level of the average task

The direct update applies nothing but its design: each epoch's signal, taken relative to the
level of the average task at that epoch (the level drifts as the policy learns; a task's
difficulty is its place among the tasks drawn with it, less how hard those were), is added
to its task's running sum; z_i is the running mean shrunk toward the average task (0) as if
it had k more looks at 0, and m, the last level, is what uncertainty's 1/l needs (tilted's
softmax ignores it). Every look counts, the warm-up's too, and the weights of epoch n use the
looks of epochs before n only.

Every weighting keeps that estimate, whatever its update, so that a run can report how far
the weights it applied were from the optimum at it (`design_corr`).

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
from typing import Literal, Protocol

import torch

from core import streams
from core.envs.tasks import GOALS_PER_CLASS
from core.weighting.spsa import (
    SpsaConfig,
    Variant,
    perturbation,
    spsa_step,
    step_sizes,
    weighted_meta_loss,
)

MAX_STEP_REWARD = 10.0  # Meta-World's rewards lie in [0, 10] per step


WeightsBy = Literal["slot", "task", "class"]
Signal = Literal["surrogate", "return-gap", "failure-rate"]
Update = Literal["spsa", "gradient", "direct"]


class Rule(Protocol):
    """A kind of weighting: what its x is, the objective J and the relative weights it
    applies, the measurement M(x; l) its updates minimise, M's optimum and the gains."""

    def start(self, slots: int) -> float:
        """Every entry's x before any update: where the weights are uniform."""
        ...

    def objective(self, values: torch.Tensor, losses: torch.Tensor) -> torch.Tensor:
        """J from the per-task surrogate losses L_i and the applied entries x_B."""
        ...

    def relative(self, values: torch.Tensor) -> torch.Tensor:
        """The weight each task's L_i gets in J, relative to a uniform mean (mean 1)."""
        ...

    def measure(self, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        """M(x_B; l), the function SPSA minimises."""
        ...

    def gradient(self, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        """grad_x M(x; l), exact."""
        ...

    def optimum(self, signal: torch.Tensor) -> torch.Tensor:
        """argmin_x M(x; l), within the clip."""
        ...

    def clip(self, values: torch.Tensor) -> torch.Tensor: ...

    def gains(self, n: int) -> tuple[float, float]:
        """(a_n, c_n) at the 1-based counter n."""
        ...

    def renormalized(self, values: torch.Tensor, n: int) -> torch.Tensor:
        """x after the n-th SPSA step, rescaled where the rule says so."""
        ...


@dataclass(frozen=True)
class PaperRule:
    """x = w: J = (1/B) sum_i (L_i / w_i^2 + ln w_i^2), r ~ w^-2, M = F(w; l); SPSA's
    decaying gains alpha_n, beta_n; w >= min_weight."""

    spsa: SpsaConfig

    def start(self, slots: int) -> float:
        return 1.0 / slots  # w = 1/T

    def objective(self, values: torch.Tensor, losses: torch.Tensor) -> torch.Tensor:
        return weighted_meta_loss(values.to(losses.dtype), losses)

    def relative(self, values: torch.Tensor) -> torch.Tensor:
        inverse = values.double() ** -2
        return inverse / inverse.mean()

    def measure(self, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        return weighted_meta_loss(values, signal)

    def gradient(self, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        """(2 / w - 2 l / w^3) / B, the paper's F."""
        return (2.0 / values - 2.0 * signal / values**3) / len(values)

    def optimum(self, signal: torch.Tensor) -> torch.Tensor:
        """w = sqrt(l)."""
        return self.clip(signal.clamp(min=0.0).sqrt())

    def clip(self, values: torch.Tensor) -> torch.Tensor:
        return values.clamp(min=self.spsa.min_weight)

    def gains(self, n: int) -> tuple[float, float]:
        return step_sizes(n, self.spsa)

    def renormalized(self, values: torch.Tensor, n: int) -> torch.Tensor:
        """||w|| = 1 every `normalize_every` steps (none when 0)."""
        every = self.spsa.normalize_every
        return values / values.norm() if every and n % every == 0 else values


@dataclass(frozen=True)
class SoftmaxRule:
    """J = sum_i p_i L_i with p a softmax of x_B, r = B p; x = 0 is uniform. Constant gain a
    and perturbation c."""

    gain: float
    perturbation: float

    def probabilities(self, values: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def start(self, slots: int) -> float:
        return 0.0

    def objective(self, values: torch.Tensor, losses: torch.Tensor) -> torch.Tensor:
        return (self.probabilities(values.to(losses.dtype)) * losses).sum()

    def relative(self, values: torch.Tensor) -> torch.Tensor:
        return len(values) * self.probabilities(values.double())

    def gains(self, n: int) -> tuple[float, float]:
        return self.gain, self.perturbation

    def renormalized(self, values: torch.Tensor, n: int) -> torch.Tensor:
        return values  # the clip alone bounds x


@dataclass(frozen=True)
class UncertaintyRule(SoftmaxRule):
    """x = s = ln w^2, p = softmax(-s_B), M = (1/B) sum_i (l_i e^-s_i + s_i); optimum
    s_i = ln l_i, so p ~ 1/l (the easy tasks up); s in [ln floor, 0]."""

    floor: float

    def probabilities(self, values: torch.Tensor) -> torch.Tensor:
        return torch.softmax(-values, dim=0)

    def measure(self, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        return (signal * torch.exp(-values) + values).mean()

    def gradient(self, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        """(1 - l e^-s) / B."""
        return (1.0 - signal * torch.exp(-values)) / len(values)

    def optimum(self, signal: torch.Tensor) -> torch.Tensor:
        """s = ln l."""
        return self.clip(signal.clamp(min=self.floor).log())

    def clip(self, values: torch.Tensor) -> torch.Tensor:
        return values.clamp(math.log(self.floor), 0.0)


@dataclass(frozen=True)
class TiltedRule(SoftmaxRule):
    """x = eta, p = softmax(eta_B), M = (1/B) sum_i (tau eta_i^2 / 2 - eta_i l_i); optimum
    eta_i = l_i / tau, so p ~ exp(l / tau) (the hard tasks up); eta in [-clip, clip]."""

    temperature: float
    tilt_clip: float

    def probabilities(self, values: torch.Tensor) -> torch.Tensor:
        return torch.softmax(values, dim=0)

    def measure(self, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        return (self.temperature * values**2 / 2 - values * signal).mean()

    def gradient(self, values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        """(tau eta - l) / B."""
        return (self.temperature * values - signal) / len(values)

    def optimum(self, signal: torch.Tensor) -> torch.Tensor:
        """eta = (l - mean l) / tau: the softmax is the same for any shift of eta, and
        centring keeps the clip on the spread of the batch's signal, not on its level."""
        return self.clip((signal - signal.mean()) / self.temperature)

    def clip(self, values: torch.Tensor) -> torch.Tensor:
        return values.clamp(-self.tilt_clip, self.tilt_clip)


@dataclass(frozen=True)
class WeightingConfig:
    """A run's weighting as the learner applies it (built by core/weighting/schema.py)."""

    rule: Rule  # the kind, with the knobs it takes
    by: WeightsBy
    entries: int  # the size of x: the meta-batch's slots, or the set's train tasks or classes
    signal: Signal
    update: Update
    variant: Variant  # SPSA's comparison: Delta or Track
    warmup_epochs: int
    permute: bool
    gain: float  # a: the gradient update's
    prior_looks: float  # k: the direct estimate's pull toward the average task


@dataclass(frozen=True)
class SignalEstimate:
    """Per entry, the running sum of its centred looks and their number; m, the level."""

    sums: torch.Tensor  # [entries] float64
    looks: torch.Tensor  # [entries] float64
    level: float | None  # the mean signal of the last batch; None before the first


@dataclass
class WeightState:
    values: torch.Tensor  # [slots or tasks] float64: w, s or eta; direct: lhat, every entry
    estimate: SignalEstimate
    previous_signal: torch.Tensor | None = None  # l_{n-1}, Track only

    @classmethod
    def unobserved(cls, values: torch.Tensor) -> WeightState:
        """x as given, before any look."""
        zeros = torch.zeros(len(values), dtype=torch.float64)
        return cls(values, SignalEstimate(zeros, zeros, None))


def initial_state(config: WeightingConfig, n_slots: int) -> WeightState:
    """w = 1/T (the paper), s = 0 or eta = 0 (uniform softmax); no looks yet."""
    start = config.rule.start(n_slots)
    return WeightState.unobserved(torch.full((config.entries,), start, dtype=torch.float64))


def observe(
    config: WeightingConfig, estimate: SignalEstimate, index: torch.Tensor, signal: torch.Tensor
) -> SignalEstimate:
    """Add one epoch's looks, each relative to the level m of the average task now.

    m = mean_B l - mean_B z: the batch's mean, less the mean difficulty of the tasks that
    happened to be drawn into it (so a batch of hard tasks does not make them look average).
    """
    signal = signal.double()
    level = signal.mean() - centred_estimate(config, estimate)[index].mean()
    return SignalEstimate(
        estimate.sums.index_add(0, index, signal - level),
        estimate.looks.index_add(0, index, torch.ones_like(signal)),
        float(level),
    )


def centred_estimate(config: WeightingConfig, estimate: SignalEstimate) -> torch.Tensor:
    """z = sums / (looks + k); 0, the average task, for an entry never looked at."""
    looks = estimate.looks + config.prior_looks
    return torch.where(looks > 0, estimate.sums / looks.clamp(min=1e-300), 0.0)


def estimated_signal(config: WeightingConfig, estimate: SignalEstimate) -> torch.Tensor:
    """lhat = m + z: every entry's signal as the estimate has it."""
    return centred_estimate(config, estimate) + (estimate.level or 0.0)


def designed_weights(
    config: WeightingConfig, estimate: SignalEstimate, index: torch.Tensor
) -> torch.Tensor:
    """The relative weights of the optimum at the estimates of the batch's entries."""
    rule = config.rule
    return rule.relative(rule.optimum(estimated_signal(config, estimate)[index]))


def is_active(config: WeightingConfig, epoch: int) -> bool:
    return epoch >= config.warmup_epochs


def entries(config: WeightingConfig, slots: int, task_indices: list[int]) -> torch.Tensor:
    """Which entries of x the epoch's slots use: its slots, its tasks or their classes."""
    if config.by == "slot":
        return torch.arange(slots, dtype=torch.long)
    by_task = torch.tensor(task_indices, dtype=torch.long)
    return by_task if config.by == "task" else by_task // GOALS_PER_CLASS


def applied_values(
    config: WeightingConfig, state: WeightState, index: torch.Tensor, *, seed: int, epoch: int
) -> torch.Tensor:
    """x_B as the objective uses it (direct: the optimum at the estimates), permuted each
    epoch under the control."""
    if config.update == "direct":
        values = config.rule.optimum(estimated_signal(config, state.estimate)[index])
    else:
        values = state.values[index]
    if config.permute:
        order = streams.weight_permutation(seed, epoch).permutation(len(values))
        values = values[torch.from_numpy(order)]
    return values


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
    *,
    epoch: int,
    seed: int,
) -> WeightState:
    """The epoch's looks into the estimate, then one step on the entries x_B of the epoch's
    tasks (SPSA's or the gradient's; none during the warm-up)."""
    signal = signal.detach().double()
    estimate = observe(config, state.estimate, index, signal)
    if config.update == "direct":
        return WeightState(estimated_signal(config, estimate), estimate)
    if not is_active(config, epoch):
        return WeightState(state.values, estimate, state.previous_signal)
    rule = config.rule
    if config.update == "gradient":
        values = state.values.clone()
        x = values[index]
        values[index] = rule.clip(x - config.gain * rule.gradient(x, signal))
        return WeightState(values, estimate)
    track = config.variant == "track"
    if track and state.previous_signal is None:
        return WeightState(state.values, estimate, signal)  # Track's first call stores l_n
    n = epoch + 1  # 1-based counter so that n^decay is defined at the first epoch
    a_n, c_n = rule.gains(n)
    delta = perturbation(seed, epoch, len(index))
    plus = state.previous_signal if track else signal
    assert plus is not None
    stepped = spsa_step(rule.measure, state.values[index], plus, signal, delta, a_n, c_n)
    values = state.values.clone()
    values[index] = rule.clip(stepped)
    return WeightState(rule.renormalized(values, n), estimate, signal if track else None)


def correlation(x: torch.Tensor, y: torch.Tensor) -> float | None:
    """Pearson's r of two vectors; None where either is constant."""
    x, y = x.double() - x.double().mean(), y.double() - y.double().mean()
    denominator = float(x.norm() * y.norm())
    return None if denominator < 1e-15 else float(x @ y) / denominator
