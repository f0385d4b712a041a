"""The meta-learner: owns theta and the SPSA state; adapts per task and makes the meta-update."""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
import torch

from core.algo.curvature import kl_curvature_product, meta_gradient, meta_terms, outer_values
from core.algo.maml import (
    OuterTask,
    TaskData,
    adapt,
    outer_losses_and_kls,
    outer_task,
    task_data,
)
from core.algo.policy import (
    NumpyParams,
    Params,
    flat,
    flatten,
    from_numpy,
    init_params,
    log_std,
    to_numpy,
    unflatten,
)
from core.algo.sampling import EpisodeBatch
from core.algo.trpo import (
    LineSearchResult,
    backtracking_line_search,
    hessian_vector_product,
    natural_gradient_step,
)
from core.specs.model import ExperimentSpec
from core.weighting import rules
from core.weighting.epoch import EpochSignal, WeightColumns, learn, weigh

# A fixed thread count for every learner, not the machine's cores: the count decides how
# reductions are split, hence the last bits of every update. Fixed, a run resumed on another
# machine, or on the in-process path, gives the same numbers bit for bit.
LEARNER_THREADS = 2


@dataclass(frozen=True)
class UpdateStats:
    """The learner's part of an epoch's metric row."""

    mean_kl: float
    ls_step: int
    meta_loss: float  # the objective the line search minimised (weighted for SPSA)
    mean_surrogate: float  # mean_i L_i at the accepted theta: comparable across algorithms
    policy_std: float  # mean of sigma = exp(log_std) at the new theta
    weighting: WeightColumns | None  # the weights' columns; None for MAML

    def columns(self) -> dict[str, Any]:
        """The row's columns by name: the weighting's are empty for MAML."""
        own = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "weighting"}
        if self.weighting is None:
            return own | dict.fromkeys(f.name for f in fields(WeightColumns))
        return own | asdict(self.weighting)


# glibc's mallopt parameters, and the largest heap-served allocation it allows (32 MiB).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD, MAX_HEAP_ALLOCATION = -1, -3, 32 * 2**20


def hold_freed_memory() -> None:
    """Serve the update's large tensors from the heap and keep what is freed there. By
    default glibc maps each allocation over its threshold afresh and unmaps it when freed, so
    every one of the thousands of 10 MB activation-sized tensors of a 2 x 512 update faults
    its pages in again: 6 s of system time in a 20 s update (4 tasks; the whole process 0.84x
    as long without it, `farm-bench` in docs/PERFORMANCE.md). Where memory comes from
    changes no bit. A no-op off glibc."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt(M_MMAP_THRESHOLD, MAX_HEAP_ALLOCATION)
    mallopt(M_TRIM_THRESHOLD, 2**31 - 1)  # the most it takes: a heap this free is returned


class MetaLearner:
    def __init__(self, spec: ExperimentSpec) -> None:
        hold_freed_memory()  # once per process would do; it is idempotent and cheap
        self.spec = spec
        self.policy = spec.policy_config()
        self.inner = spec.inner_step()
        self.advantages = spec.advantage_config()
        self.trpo = spec.trpo_config()
        self.theta: Params = init_params(self.policy, spec.seed)
        self.weighting = spec.weighting_config() if spec.uses_spsa else None
        self.weights = (
            None
            if self.weighting is None
            else rules.initial_state(self.weighting, spec.meta_batch_size)
        )
        # (epoch, {slot i: (D_i, theta'_i)}) of the meta-batch, kept by `adapt` for the
        # meta-update, so the pre-adaptation episodes are neither sent nor adapted twice.
        self._kept: tuple[int, dict[int, tuple[TaskData, Params]]] | None = None

    # -- per-task adaptation -------------------------------------------------------------

    def _adapt(self, batch: EpisodeBatch) -> tuple[TaskData, Params]:
        """D_i and theta'_i = theta - alpha grad L_in(theta; D_i) (detached)."""
        data = task_data(batch, self.advantages)
        leaves = {k: v.detach().requires_grad_() for k, v in self.theta.items()}
        adapted = adapt(self.policy, leaves, data, self.inner, False)
        return data, {k: v.detach() for k, v in adapted.items()}

    def policy_params(self) -> NumpyParams:
        return to_numpy(self.theta)

    def adapt(
        self,
        batches: list[EpisodeBatch],
        keep: int | None = None,
        slots: Sequence[int] | None = None,
    ) -> list[NumpyParams]:
        """theta'_i for each task's pre-adaptation episodes D_i; `keep`: the epoch whose
        meta-update uses them (meta-train), None for a meta-test. `slots`: the meta-batch
        slots of `batches` (default 0, 1, ...), so that an epoch's tasks can be adapted one
        at a time, as their episodes arrive; each task's theta'_i depends on its D_i alone."""
        adapted = [self._adapt(b) for b in batches]
        if keep is not None:
            if self._kept is None or self._kept[0] != keep:
                self._kept = (keep, {})
            slots = range(len(batches)) if slots is None else slots
            self._kept[1].update(zip(slots, adapted, strict=True))
        return [to_numpy(theta_i) for _, theta_i in adapted]

    # -- meta-update -----------------------------------------------------------------------

    def meta_update(
        self,
        post: list[EpisodeBatch],
        epoch: int,
        task_indices: list[int],
        pre: list[EpisodeBatch] | None = None,
    ) -> UpdateStats:
        """The outer step on D'_i; D_i and theta'_i as kept by `adapt` this epoch, or
        adapted here from `pre` (a fixed batch, in tests and benchmarks).

        In four named steps: the tasks' outer data, the (weighted) objective J, TRPO's
        step on J, and the weights' update from this epoch's signal."""
        tasks = self._outer_tasks(post, epoch, pre)
        weights = weigh(
            self.weighting, self.weights, len(tasks), task_indices, seed=self.spec.seed, epoch=epoch
        )
        leaves = {k: v.detach().requires_grad_() for k, v in self.theta.items()}
        losses, gradient, curvature = self._gradient_and_curvature(leaves, tasks, weights.objective)
        result = self._trpo_step(leaves, tasks, losses, gradient, curvature, weights.objective)
        self.theta = {k: v.detach().clone() for k, v in unflatten(result.theta, leaves).items()}
        surrogate: torch.Tensor = result.extras  # type: ignore[assignment]
        stats = UpdateStats(
            mean_kl=result.kl,
            ls_step=result.step,
            meta_loss=result.loss,
            mean_surrogate=float(surrogate.mean()),
            policy_std=float(log_std(self.theta).exp().mean()),
            weighting=None,
        )
        if self.weighting is None or self.weights is None:
            return stats
        measured = EpochSignal(
            surrogate,
            torch.tensor([b.mean_return for b in post]),
            torch.tensor([b.success_rate for b in post]),
            self.spec.max_episode_steps,
            result.step,
        )
        self.weights, columns = learn(
            self.weighting, self.weights, weights, measured, seed=self.spec.seed, epoch=epoch
        )
        return replace(stats, weighting=columns)

    def _outer_tasks(
        self, post: list[EpisodeBatch], epoch: int, pre: list[EpisodeBatch] | None
    ) -> list[OuterTask]:
        """(D_i, D'_i, theta'_i, log pi_old_i on D'_i) of every slot."""
        if pre is not None:
            adapted = [self._adapt(b) for b in pre]
        elif (
            self._kept is not None
            and self._kept[0] == epoch
            and sorted(self._kept[1]) == list(range(len(post)))
        ):
            adapted = [self._kept[1][slot] for slot in range(len(post))]
        else:
            raise RuntimeError(f"epoch {epoch}: its meta-batch was not adapted by this learner")
        self._kept = None
        return [
            outer_task(self.policy, pre_data, task_data(post_batch, self.advantages), old)
            for (pre_data, old), post_batch in zip(adapted, post, strict=True)
        ]

    def _gradient_and_curvature(
        self,
        leaves: Params,
        tasks: list[OuterTask],
        objective: Callable[[torch.Tensor], torch.Tensor],
    ) -> tuple[torch.Tensor, torch.Tensor, Callable[[torch.Tensor], torch.Tensor]]:
        """The L_i at theta, g = grad J, and v -> (H + damping I) v, H the Hessian of the mean
        KL_i at theta: by hand (`gauss-newton`, core/algo/curvature.py) or by autograd through
        the adaptation step (`exact`)."""
        t = self.trpo
        if t.curvature == "gauss-newton":
            terms = meta_terms(self.policy, leaves, tasks, self.inner, t.curvature_subsample)
            # At theta, theta'_i is the policy that collected D'_i: every ratio is 1, so
            # L_i = -mean_t A'_t, with no forward pass.
            losses = torch.stack([-x.post.advantages.mean() for x in tasks])
            at = losses.clone().requires_grad_()
            (loss_weights,) = torch.autograd.grad(objective(at), at)
            return (
                losses,
                meta_gradient(terms, loss_weights),
                kl_curvature_product(self.policy, terms, t.cg_damping),
            )
        losses, kls = outer_losses_and_kls(self.policy, leaves, tasks, self.inner)
        gradient = flat(
            torch.autograd.grad(objective(losses), list(leaves.values()), retain_graph=True)
        )
        curvature = hessian_vector_product(kls.mean(), list(leaves.values()), t.cg_damping)
        return losses.detach(), gradient, curvature

    def _trpo_step(
        self,
        leaves: Params,
        tasks: list[OuterTask],
        losses: torch.Tensor,
        gradient: torch.Tensor,
        curvature: Callable[[torch.Tensor], torch.Tensor],
        objective: Callable[[torch.Tensor], torch.Tensor],
    ) -> LineSearchResult:
        """The natural-gradient step on J, then the line search; its extras: the L_i at the
        accepted theta."""
        t = self.trpo
        full_step = natural_gradient_step(gradient, curvature, t.max_kl, t.cg_iters)
        # Values only: the first-order path gives the same numbers without the inner graph.
        values_only = replace(self.inner, first_order=True)

        def values(candidate: Params) -> tuple[torch.Tensor, torch.Tensor]:
            if t.curvature == "gauss-newton":  # by hand, no graph at all
                return outer_values(self.policy, candidate, tasks, self.inner)
            graph = {k: v.detach().requires_grad_() for k, v in candidate.items()}
            new_losses, new_kls = outer_losses_and_kls(self.policy, graph, tasks, values_only)
            return new_losses.detach(), new_kls.detach()

        def evaluate(vector: torch.Tensor) -> tuple[float, float, torch.Tensor]:
            new_losses, new_kls = values(unflatten(vector.detach(), leaves))
            return float(objective(new_losses)), float(new_kls.mean()), new_losses

        return backtracking_line_search(
            evaluate,
            flatten(leaves).detach(),
            full_step,
            loss_before=float(objective(losses)),
            extras_before=losses,
            max_kl=t.max_kl,
            step_scale=t.step_scale,
            backtrack_ratio=t.backtrack_ratio,
            max_steps=t.line_search_steps,
        )

    # -- checkpointing ---------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything the learner needs to continue: theta, the weights and their estimate.

        The linear baseline is refitted on every batch and task draws and perturbations are
        pure functions of (seed, epoch), so there is no other state to keep.
        """
        state: dict[str, Any] = {"theta": self.policy_params()}
        if self.weights is not None:
            state["spsa_weights"] = self.weights.values.numpy().copy()
            prev = self.weights.previous_signal
            state["spsa_previous_losses"] = None if prev is None else prev.numpy().copy()
            estimate = self.weights.estimate
            state["signal_sums"] = estimate.sums.numpy().copy()
            state["signal_looks"] = estimate.looks.numpy().copy()
            state["signal_level"] = estimate.level
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.theta = {k: v.clone() for k, v in from_numpy(state["theta"]).items()}
        if self.weights is not None:
            prev = state.get("spsa_previous_losses")
            weights = rules.WeightState.unobserved(
                torch.from_numpy(np.array(state["spsa_weights"]))
            )
            # A checkpoint written before the estimate existed resumes with none: only its
            # diagnostic starts afresh (an SPSA update does not read it).
            if "signal_sums" in state:
                weights.estimate = rules.SignalEstimate(
                    torch.from_numpy(np.array(state["signal_sums"])),
                    torch.from_numpy(np.array(state["signal_looks"])),
                    None if state.get("signal_level") is None else float(state["signal_level"]),
                )
            weights.previous_signal = None if prev is None else torch.from_numpy(np.array(prev))
            self.weights = weights
