"""A weighting's epoch, as the meta-update meets it: two calls, one on each side of TRPO.

Before the step, `weigh` gives the epoch's objective J over the per-task losses L_i: the
weighted J = sum_i p_i L_i / B of the weighting's rule at the values x_B it applies this epoch
(the plain mean in the warm-up, and for MAML, which has no weighting). After the step,
`learn` feeds the epoch's signal l_i to the weighting's update of x and returns the new state
with what the metric row shows of it: x after the update, the relative weights as applied,
the signal, and their correlations (`core/weighting/rules.py` holds each rule and update).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import torch

from core.weighting import rules
from core.weighting.rules import WeightingConfig, WeightState


def plain_mean(losses: torch.Tensor) -> torch.Tensor:
    """MAML's J = mean_i L_i."""
    return losses.mean()


@dataclass(frozen=True)
class EpochWeights:
    """How one epoch weights its tasks: MAML's J = mean_i L_i has no entries and no values."""

    index: torch.Tensor | None  # the entries of x the slots use
    applied: torch.Tensor | None  # x_B as applied (permuted under the control)
    active: bool  # past the warm-up: J is the weighted objective
    objective: Callable[[torch.Tensor], torch.Tensor]  # J from the per-task L_i


UNWEIGHTED = EpochWeights(None, None, False, plain_mean)


def weigh(
    config: WeightingConfig | None,
    state: WeightState | None,
    slots: int,
    task_indices: list[int],
    *,
    seed: int,
    epoch: int,
) -> EpochWeights:
    """The entries of x the epoch's slots use (per train task of `task_indices`, or per
    slot), the values applied, and J over the L_i."""
    if config is None or state is None:
        return UNWEIGHTED
    index = rules.entries(config, slots, task_indices)
    applied = rules.applied_values(config, state, index, seed=seed, epoch=epoch)
    active = rules.is_active(config, epoch)
    # In the warm-up J is MAML's plain mean, whatever x holds meanwhile.
    objective = partial(config.rule.objective, applied) if active else plain_mean
    return EpochWeights(index, applied, active, objective)


@dataclass(frozen=True)
class WeightColumns:
    """The weighting's columns of the epoch's metric row (`EpochMetrics`' names)."""

    spsa_weights: tuple[float, ...]  # x after the update, every entry
    relative_weights: tuple[float, ...]  # p_i as applied this epoch, slot order
    weight_signal: tuple[float, ...]  # l_i of this epoch, slot order
    weight_signal_corr: float | None  # Pearson's r of the two above
    weight_design_corr: float | None  # r of the applied p_i and the optimum at the estimates


@dataclass(frozen=True)
class EpochSignal:
    """What the epoch measured of each slot's task, in slot order."""

    surrogate: torch.Tensor  # L_i at the accepted theta
    returns: torch.Tensor  # mean post-adaptation episode return
    successes: torch.Tensor  # post-adaptation success rate
    max_episode_steps: int
    accepted_step: int  # the line search's accepted index, -1 if it accepted none


def learn(
    config: WeightingConfig,
    state: WeightState,
    weights: EpochWeights,
    measured: EpochSignal,
    *,
    seed: int,
    epoch: int,
) -> tuple[WeightState, WeightColumns]:
    """The weights' update from this epoch's signal l_i, and its columns of the row."""
    assert weights.index is not None and weights.applied is not None
    signal = rules.task_signal(
        config,
        measured.surrogate,
        measured.returns,
        measured.successes,
        measured.max_episode_steps,
    )
    # Before this epoch's looks: the estimate the applied weights could have used (the
    # warm-up applies uniform weights, which have no r with anything).
    designed = (
        rules.designed_weights(config, state.estimate, weights.index) if weights.active else None
    )
    # The paper's signal is measured at the accepted theta: no step, no measurement.
    # A difficulty signal does not depend on the step, so it always counts.
    if config.signal != "surrogate" or measured.accepted_step >= 0:
        state = rules.update(config, state, weights.index, signal, epoch=epoch, seed=seed)
    # As applied: the warm-up's J is the plain mean, whatever x holds meanwhile.
    relative = (
        config.rule.relative(weights.applied)
        if weights.active
        else torch.ones(len(weights.index), dtype=torch.float64)
    )
    columns = WeightColumns(
        spsa_weights=tuple(state.values.tolist()),
        relative_weights=tuple(relative.tolist()),
        weight_signal=tuple(signal.tolist()),
        weight_signal_corr=rules.correlation(relative, signal),
        weight_design_corr=None if designed is None else rules.correlation(relative, designed),
    )
    return state, columns
