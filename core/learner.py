"""The meta-learner: owns theta and the SPSA state; adapts per task and makes the meta-update."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from core.maml import OuterTask, TaskData, adapt, outer_losses_and_kls, task_data
from core.policy import (
    NumpyParams,
    Params,
    PolicyConfig,
    flatten,
    from_numpy,
    init_params,
    log_prob,
    to_numpy,
    unflatten,
)
from core.sampling import EpisodeBatch
from core.spec import ExperimentSpec
from core.spsa import SpsaConfig, SpsaState, spsa_active, spsa_update, weighted_meta_loss
from core.trpo import backtracking_line_search, hessian_vector_product, natural_gradient_step

# A fixed thread count for every learner, not the machine's cores: the count decides how
# reductions are split, hence the last bits of every update. Fixed, a run resumed on another
# machine, or on the in-process path, gives the same numbers bit for bit.
LEARNER_THREADS = 2


def policy_config(spec: ExperimentSpec) -> PolicyConfig:
    return PolicyConfig(
        hidden_sizes=tuple(spec.hidden_sizes),
        output_tanh=spec.output_tanh,
        log_prob_reduction=spec.log_prob_reduction,
    )


def spsa_config(spec: ExperimentSpec) -> SpsaConfig:
    return SpsaConfig(
        variant="delta" if spec.algorithm == "maml-spsa-delta" else "track",
        warmup_epochs=spec.spsa_warmup_epochs,
        alpha=spec.spsa_alpha,
        alpha_decay=spec.spsa_alpha_decay,
        beta=spec.spsa_beta,
        beta_decay=spec.spsa_beta_decay,
        schedule=spec.spsa_schedule,
        normalize_every=spec.spsa_normalize_every,
        min_weight=spec.spsa_min_weight,
    )


@dataclass(frozen=True)
class UpdateStats:
    mean_kl: float
    ls_step: int
    meta_loss: float
    spsa_weights: tuple[float, ...] | None


class MetaLearner:
    def __init__(self, spec: ExperimentSpec) -> None:
        self.spec = spec
        self.policy = policy_config(spec)
        self.theta: Params = init_params(self.policy, spec.seed)
        self.spsa_config = spsa_config(spec) if spec.uses_spsa else None
        self.spsa = SpsaState.initial(spec.meta_batch_size) if spec.uses_spsa else None

    # -- per-task adaptation -------------------------------------------------------------

    def _task_data(self, batch: EpisodeBatch) -> TaskData:
        s = self.spec
        return task_data(batch, s.discount, s.gae_lambda, s.normalize_advantages)

    def _adapt(self, theta: Params, data: TaskData) -> Params:
        leaves = {k: v.detach().requires_grad_() for k, v in theta.items()}
        adapted = adapt(self.policy, leaves, data, self.spec.inner_lr, self.spec.inner_steps, False)
        return {k: v.detach() for k, v in adapted.items()}

    def policy_params(self) -> NumpyParams:
        return to_numpy(self.theta)

    def adapt(self, batches: list[EpisodeBatch]) -> list[NumpyParams]:
        """theta'_i for each task's pre-adaptation episodes D_i."""
        return [to_numpy(self._adapt(self.theta, self._task_data(b))) for b in batches]

    # -- meta-update -----------------------------------------------------------------------

    def _objective(self, losses: torch.Tensor, epoch: int) -> torch.Tensor:
        if self.spsa is not None and spsa_active(self.spsa_config, epoch):
            return weighted_meta_loss(self.spsa.weights.to(losses.dtype), losses)
        return losses.mean()

    def meta_update(
        self, pre: list[EpisodeBatch], post: list[EpisodeBatch], epoch: int
    ) -> UpdateStats:
        s = self.spec
        tasks = []
        for pre_batch, post_batch in zip(pre, post, strict=True):
            pre_data, post_data = self._task_data(pre_batch), self._task_data(post_batch)
            old = self._adapt(self.theta, pre_data)
            with torch.no_grad():
                old_lp = log_prob(self.policy, old, post_data.observations, post_data.actions)
            tasks.append(OuterTask(pre_data, post_data, old, old_lp))

        leaves = {k: v.detach().requires_grad_() for k, v in self.theta.items()}
        params = list(leaves.values())
        losses, kls = outer_losses_and_kls(
            self.policy, leaves, tasks, s.inner_lr, s.inner_steps, s.first_order
        )
        objective = self._objective(losses, epoch)
        grads = torch.autograd.grad(objective, params, retain_graph=True)
        gradient = torch.cat([g.reshape(-1) for g in grads])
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
            return float(self._objective(new_losses, epoch)), float(new_kls.mean()), new_losses

        result = backtracking_line_search(
            evaluate,
            flatten(leaves).detach(),
            full_step,
            loss_before=float(objective.detach()),
            extras_before=losses.detach(),
            max_kl=s.max_kl,
            step_scale=s.meta_lr,
            backtrack_ratio=s.backtrack_ratio,
            max_steps=s.ls_max_steps,
        )
        self.theta = {k: v.detach().clone() for k, v in unflatten(result.theta, leaves).items()}
        if self.spsa is not None and result.step >= 0:
            self.spsa = spsa_update(self.spsa, result.extras, epoch, s.seed, self.spsa_config)
        return UpdateStats(
            mean_kl=result.kl,
            ls_step=result.step,
            meta_loss=result.loss,
            spsa_weights=None if self.spsa is None else tuple(self.spsa.weights.tolist()),
        )

    # -- checkpointing ---------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything the learner needs to continue: theta and the SPSA state.

        The linear baseline is refitted on every batch and task draws and perturbations are
        pure functions of (seed, epoch), so there is no other state to keep.
        """
        state: dict[str, Any] = {"theta": self.policy_params()}
        if self.spsa is not None:
            state["spsa_weights"] = self.spsa.weights.numpy().copy()
            prev = self.spsa.previous_losses
            state["spsa_previous_losses"] = None if prev is None else prev.numpy().copy()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.theta = {k: v.clone() for k, v in from_numpy(state["theta"]).items()}
        if self.spsa is not None:
            prev = state.get("spsa_previous_losses")
            self.spsa = SpsaState(
                torch.from_numpy(np.array(state["spsa_weights"])),
                None if prev is None else torch.from_numpy(np.array(prev)),
            )
