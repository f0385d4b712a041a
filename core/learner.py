"""The meta-learner: owns theta and the SPSA state; adapts per task and makes the meta-update."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from core import weighting
from core.envs import N_ML1_TASKS
from core.maml import (
    OuterTask,
    TaskData,
    adapt,
    gauss_newton_kl_product,
    outer_losses_and_kls,
    task_data,
)
from core.policy import (
    NumpyParams,
    Params,
    flat,
    flatten,
    from_numpy,
    init_params,
    log_prob,
    to_numpy,
    unflatten,
)
from core.sampling import EpisodeBatch
from core.spec import ExperimentSpec
from core.trpo import backtracking_line_search, hessian_vector_product, natural_gradient_step

# A fixed thread count for every learner, not the machine's cores: the count decides how
# reductions are split, hence the last bits of every update. Fixed, a run resumed on another
# machine, or on the in-process path, gives the same numbers bit for bit.
LEARNER_THREADS = 2


@dataclass(frozen=True)
class UpdateStats:
    mean_kl: float
    ls_step: int
    meta_loss: float  # the objective the line search minimised (weighted for SPSA)
    mean_surrogate: float  # mean_i L_i at the accepted theta: comparable across algorithms
    spsa_weights: tuple[float, ...] | None  # x after the update, every entry
    relative_weights: tuple[float, ...] | None  # r_i as applied this epoch, slot order
    weight_signal: tuple[float, ...] | None  # l_i of this epoch, slot order
    weight_signal_corr: float | None  # Pearson's r of the two above
    weight_design_corr: float | None  # r of the applied r_i and the optimum at the estimates


class MetaLearner:
    def __init__(self, spec: ExperimentSpec) -> None:
        self.spec = spec
        self.policy = spec.policy_config()
        self.theta: Params = init_params(self.policy, spec.seed)
        self.weighting = spec.weighting_config() if spec.uses_spsa else None
        self.weights = (
            None
            if self.weighting is None
            else weighting.initial_state(self.weighting, spec.meta_batch_size, N_ML1_TASKS)
        )
        # (epoch, {slot i: (D_i, theta'_i)}) of the meta-batch, kept by `adapt` for the
        # meta-update, so the pre-adaptation episodes are neither sent nor adapted twice.
        self._kept: tuple[int, dict[int, tuple[TaskData, Params]]] | None = None

    # -- per-task adaptation -------------------------------------------------------------

    def _task_data(self, batch: EpisodeBatch) -> TaskData:
        s = self.spec
        scaling = s.advantage_scaling if s.normalize_advantages else None
        return task_data(batch, s.discount, s.gae_lambda, scaling)

    def _adapt(self, batch: EpisodeBatch) -> tuple[TaskData, Params]:
        """D_i and theta'_i = theta - alpha grad L_in(theta; D_i) (detached)."""
        data = self._task_data(batch)
        leaves = {k: v.detach().requires_grad_() for k, v in self.theta.items()}
        adapted = adapt(self.policy, leaves, data, self.spec.inner_lr, self.spec.inner_steps, False)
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
        adapted here from `pre` (a fixed batch, in tests and benchmarks)."""
        s = self.spec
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
        tasks = []
        for (pre_data, old), post_batch in zip(adapted, post, strict=True):
            post_data = self._task_data(post_batch)
            with torch.no_grad():
                old_lp = log_prob(self.policy, old, post_data.observations, post_data.actions)
            tasks.append(OuterTask(pre_data, post_data, old, old_lp))

        config, state = self.weighting, self.weights
        weighted = config is not None and weighting.is_active(config, epoch)
        index = applied = None
        if config is not None and state is not None:
            index = weighting.entries(config, len(tasks), task_indices)
            applied = weighting.applied_values(config, state, index, s.seed, epoch)

        def objective(losses: torch.Tensor) -> torch.Tensor:
            if weighted:
                assert config is not None and applied is not None
                return weighting.objective(config, applied, losses)
            return losses.mean()

        leaves = {k: v.detach().requires_grad_() for k, v in self.theta.items()}
        params = list(leaves.values())
        losses, kls = outer_losses_and_kls(
            self.policy, leaves, tasks, s.inner_lr, s.inner_steps, s.first_order
        )
        objective_before = objective(losses)
        grads = torch.autograd.grad(objective_before, params, retain_graph=True)
        gradient = flat(grads)
        if s.curvature == "gauss-newton":
            hvp = gauss_newton_kl_product(
                self.policy,
                leaves,
                tasks,
                s.inner_lr,
                s.first_order,
                s.cg_damping,
                s.curvature_subsample,
            )
        else:
            hvp = hessian_vector_product(kls.mean(), params, s.cg_damping)
        full_step = natural_gradient_step(gradient, hvp, s.max_kl, s.cg_iters)

        def evaluate(vector: torch.Tensor) -> tuple[float, float, torch.Tensor]:
            candidate = {
                k: v.detach().requires_grad_() for k, v in unflatten(vector, leaves).items()
            }
            # Values only: the first-order path gives the same numbers without the inner graph.
            new_losses, new_kls = outer_losses_and_kls(
                self.policy, candidate, tasks, s.inner_lr, s.inner_steps, first_order=True
            )
            new_losses, new_kls = new_losses.detach(), new_kls.detach()
            return float(objective(new_losses)), float(new_kls.mean()), new_losses

        result = backtracking_line_search(
            evaluate,
            flatten(leaves).detach(),
            full_step,
            loss_before=float(objective_before.detach()),
            extras_before=losses.detach(),
            max_kl=s.max_kl,
            step_scale=s.meta_lr,
            backtrack_ratio=s.backtrack_ratio,
            max_steps=s.ls_max_steps,
        )
        self.theta = {k: v.detach().clone() for k, v in unflatten(result.theta, leaves).items()}
        surrogate: torch.Tensor = result.extras  # type: ignore[assignment]
        stats = UpdateStats(
            mean_kl=result.kl,
            ls_step=result.step,
            meta_loss=result.loss,
            mean_surrogate=float(surrogate.mean()),
            spsa_weights=None,
            relative_weights=None,
            weight_signal=None,
            weight_signal_corr=None,
            weight_design_corr=None,
        )
        if config is None or state is None or index is None or applied is None:
            return stats

        signal = weighting.task_signal(
            config,
            surrogate,
            torch.tensor([b.mean_return for b in post]),
            torch.tensor([b.success_rate for b in post]),
            s.max_episode_steps,
        )
        # Before this epoch's looks: the estimate the applied weights could have used (the
        # warm-up applies uniform weights, which have no r with anything).
        designed = weighting.designed_weights(config, state.estimate, index) if weighted else None
        # The paper's signal is measured at the accepted theta: no step, no measurement.
        # A difficulty signal does not depend on the step, so it always counts.
        if config.signal != "surrogate" or result.step >= 0:
            state = weighting.update(config, state, index, signal, epoch, s.seed)
        self.weights = state
        relative = weighting.relative_weights(config, applied)
        return replace(
            stats,
            spsa_weights=tuple(state.values.tolist()),
            relative_weights=tuple(relative.tolist()),
            weight_signal=tuple(signal.tolist()),
            weight_signal_corr=weighting.correlation(relative, signal),
            weight_design_corr=None
            if designed is None
            else weighting.correlation(relative, designed),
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
            weights = weighting.WeightState.unobserved(
                torch.from_numpy(np.array(state["spsa_weights"]))
            )
            # A checkpoint written before the estimate existed resumes with none: only its
            # diagnostic starts afresh (an SPSA update does not read it).
            if "signal_sums" in state:
                weights.estimate = weighting.SignalEstimate(
                    torch.from_numpy(np.array(state["signal_sums"])),
                    torch.from_numpy(np.array(state["signal_looks"])),
                    None if state.get("signal_level") is None else float(state["signal_level"]),
                )
            weights.previous_signal = None if prev is None else torch.from_numpy(np.array(prev))
            self.weights = weights
