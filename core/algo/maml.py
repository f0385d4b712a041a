"""MAML for RL: the inner (adaptation) step and the outer surrogate and KL.

    theta'_i = theta - inner_lr * grad L_in_i(theta),   L_in_i = -mean_t log pi_theta(a|s) A_t
    L_i(theta) = -mean_t exp(log pi_theta'_i(a|s) - log pi_old_i(a|s)) A'_t      on D'_i
    KL_i(theta) = mean_t KL(pi_old_i || pi_theta'_i)                              on D'_i

With `create_graph=True` the adapted parameters keep the graph of the inner gradient, so
the outer gradient is the full second-order MAML gradient.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from core.algo.advantages import AdvantageConfig, compute_advantages
from core.algo.policy import (
    Params,
    PolicyConfig,
    action_mean,
    gaussian_log_prob,
    kl_divergence,
    log_prob,
    log_std,
)
from core.algo.sampling import EpisodeBatch


@dataclass(frozen=True)
class InnerStep:
    """The adaptation: `steps` times theta' = theta - lr * grad L_in; first order: no gradient
    through it in the outer step."""

    lr: float
    steps: int
    first_order: bool


@dataclass
class TaskData:
    """One task's episodes flattened to steps, with advantages, as tensors."""

    observations: torch.Tensor  # [N, obs_dim]
    actions: torch.Tensor  # [N, action_dim]
    advantages: torch.Tensor  # [N]


def task_data(batch: EpisodeBatch, advantages: AdvantageConfig) -> TaskData:
    obs = torch.from_numpy(batch.observations)
    values = compute_advantages(obs, torch.from_numpy(batch.rewards), advantages)
    return TaskData(
        observations=obs.reshape(-1, obs.shape[-1]),
        actions=torch.from_numpy(batch.actions).reshape(-1, batch.actions.shape[-1]),
        advantages=values.reshape(-1),
    )


def inner_loss(policy: PolicyConfig, params: Params, data: TaskData) -> torch.Tensor:
    return -(log_prob(policy, params, data.observations, data.actions) * data.advantages).mean()


def adapt(
    policy: PolicyConfig,
    params: Params,
    data: TaskData,
    inner: InnerStep,
    create_graph: bool,
) -> Params:
    """theta' after `inner.steps` gradient steps on the inner loss."""
    adapted = params
    for _ in range(inner.steps):
        loss = inner_loss(policy, adapted, data)
        grads = torch.autograd.grad(loss, list(adapted.values()), create_graph=create_graph)
        adapted = {
            name: p - inner.lr * g for (name, p), g in zip(adapted.items(), grads, strict=True)
        }
    return adapted


def surrogate(
    new_log_prob: torch.Tensor, old_log_prob: torch.Tensor, advantages: torch.Tensor
) -> torch.Tensor:
    """L = -mean_t exp(log pi_new(a|s) - log pi_old(a|s)) A_t."""
    return -(torch.exp(new_log_prob - old_log_prob) * advantages).mean()


def surrogate_loss(
    policy: PolicyConfig, adapted: Params, data: TaskData, old_log_prob: torch.Tensor
) -> torch.Tensor:
    new_log_prob = log_prob(policy, adapted, data.observations, data.actions)
    return surrogate(new_log_prob, old_log_prob, data.advantages)


def mean_kl(policy: PolicyConfig, old: Params, adapted: Params, data: TaskData) -> torch.Tensor:
    return kl_divergence(policy, old, adapted, data.observations).mean()


@dataclass
class OuterTask:
    """What the outer objective needs of task i: D_i, D'_i and the policy that collected D'_i."""

    pre: TaskData
    post: TaskData
    old_params: Params  # theta'_i at the current theta, detached
    old_mean: torch.Tensor  # pi_old_i's action mean on D'_i
    old_log_prob: torch.Tensor  # log pi_old_i(a|s) on D'_i


@torch.no_grad()
def outer_task(policy: PolicyConfig, pre: TaskData, post: TaskData, old: Params) -> OuterTask:
    mean = action_mean(policy, old, post.observations)
    return OuterTask(
        pre, post, old, mean, gaussian_log_prob(policy, mean, log_std(old), post.actions)
    )


def outer_losses_and_kls(
    policy: PolicyConfig,
    theta: Params,
    tasks: list[OuterTask],
    inner: InnerStep,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-task surrogate losses L_i(theta) and KL_i(theta), each of shape [T]."""
    losses, kls = [], []
    for task in tasks:
        adapted = adapt(policy, theta, task.pre, inner, create_graph=not inner.first_order)
        if inner.first_order:
            # First-order MAML: theta'_i depends on theta only through the identity term.
            adapted = {
                name: theta[name] + (p - theta[name]).detach() for name, p in adapted.items()
            }
        losses.append(surrogate_loss(policy, adapted, task.post, task.old_log_prob))
        kls.append(mean_kl(policy, task.old_params, adapted, task.post))
    return torch.stack(losses), torch.stack(kls)


def every(data: TaskData, k: int) -> TaskData:
    """Every k-th step of a task's data."""
    if k == 1:
        return data
    return TaskData(data.observations[::k], data.actions[::k], data.advantages[::k])
