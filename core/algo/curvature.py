"""The curvature of MAML's KL, H = (1/T) sum_i J_i^T F_i J_i, and the meta-gradient
sum_i w_i J_i^T grad L_i, multiplied out by hand.

At the current theta the adapted policy theta'_i is the one that collected D'_i, so KL_i and
its gradient in theta' vanish there and its Hessian in theta is exactly J_i^T F_i J_i
(docs/ALGORITHM.md, step 6):

    J_i = I - inner_lr * Hess L_in_i(theta)       (I for first-order MAML; with K inner
                                                   steps the product of K such factors)
    F_i = Hess_phi mean_t KL(pi_old_i || pi_phi) at phi = theta'_i
        = mean_t  J_mu(s_t)^T diag(c / sigma^2) J_mu(s_t)   and  2c I  on the log stds

(c = 1 when log-probabilities sum over action dimensions, 1 / action_dim when they average.)
The meta-gradient is MAML's chain rule through the same J_i: the surrogate's gradient at
theta'_i (where its ratio is 1, the gradient of -mean_t A'_t log pi), times J_i.
The line search's trial values, L_i and KL_i at a candidate theta, are taken the same way
(`outer_values`): the inner steps' gradients by backpropagation, one forward on D'_i.
Every product is written out for the tanh MLP of core/algo/policy.py as forward tangents
(the R-operator, `jvp`) and reverse cotangents (`vjp`): a product is a handful of matrix
products per layer on activations cached once per meta-update, with no autograd graph, no
double backward through tanh, and none of the third-order terms that Pearlmutter's product
through the adaptation step computes and that vanish at this theta.

Every function is pure; `tests/core/test_maml_trpo.py` checks each against autograd.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from core.algo.maml import InnerStep, OuterTask, TaskData, every, surrogate
from core.algo.policy import (
    MIN_LOG_STD,
    Params,
    PolicyConfig,
    flat,
    gaussian_kl,
    gaussian_log_prob,
    log_std,
    unflatten,
)


def _activated(config: PolicyConfig, layer: int) -> bool:
    return layer < len(config.hidden_sizes) or config.output_tanh


@dataclass(frozen=True)
class Forward:
    """The MLP's activations at fixed parameters and states: x_0 = s, ..., x_L = mu, and the
    tanh slopes 1 - x_{l+1}^2 (None where a layer is linear)."""

    params: Params
    xs: list[torch.Tensor]
    slopes: list[torch.Tensor | None]


def forward(config: PolicyConfig, params: Params, obs: torch.Tensor) -> Forward:
    xs: list[torch.Tensor] = [obs]
    slopes: list[torch.Tensor | None] = []
    for layer in range(len(config.hidden_sizes) + 1):
        z = torch.addmm(params[f"b{layer}"], xs[-1], params[f"w{layer}"].T)
        if _activated(config, layer):
            x = torch.tanh(z)
            xs.append(x)
            slopes.append(1 - x * x)
        else:
            xs.append(z)
            slopes.append(None)
    return Forward(params, xs, slopes)


def jvp(fwd: Forward, tangent: Params) -> list[torch.Tensor | None]:
    """The tangents x_dot_l of every activation along a parameter direction (x_dot_0 = None:
    the states do not move); the last is J_mu v."""
    dots: list[torch.Tensor | None] = [None]
    for layer, slope in enumerate(fwd.slopes):
        z_dot = torch.addmm(tangent[f"b{layer}"], fwd.xs[layer], tangent[f"w{layer}"].T)
        below = dots[-1]
        if below is not None:
            z_dot = torch.addmm(z_dot, below, fwd.params[f"w{layer}"].T)
        dots.append(z_dot if slope is None else slope * z_dot)
    return dots


@dataclass(frozen=True)
class Backprop:
    """Backpropagation of one cotangent g on mu, kept per layer: delta_l = dL/dz_l, and for
    a tanh layer bend_l = 2 (dL/dx_{l+1}) x_{l+1}, the cotangent times the slope's
    derivative (d(1 - x^2) = -2 x x_dot), which `vjp_tangent` needs."""

    fwd: Forward
    deltas: list[torch.Tensor]
    bends: list[torch.Tensor | None] | None


def backprop(fwd: Forward, cotangent: torch.Tensor, keep_bends: bool = True) -> Backprop:
    deltas: list[torch.Tensor] = []
    bends: list[torch.Tensor | None] = []
    g = cotangent
    for layer in reversed(range(len(fwd.slopes))):
        slope = fwd.slopes[layer]
        if keep_bends:
            bends.insert(0, None if slope is None else 2 * g * fwd.xs[layer + 1])
        if slope is not None:
            g = g * slope
        deltas.insert(0, g)
        if layer > 0:
            g = g @ fwd.params[f"w{layer}"]
    return Backprop(fwd, deltas, bends if keep_bends else None)


def parameter_gradient(bp: Backprop) -> Params:
    """The network parameters' gradient: dL/dW_l = delta_l^T x_l, dL/db_l = sum_t delta_l."""
    out: Params = {}
    for layer, delta in enumerate(bp.deltas):
        out[f"w{layer}"] = delta.T @ bp.fwd.xs[layer]
        out[f"b{layer}"] = delta.sum(0)
    return out


def vjp(fwd: Forward, cotangent: torch.Tensor) -> Params:
    """J_mu^T g: the network parameters' gradient of sum_t g_t . mu(s_t)."""
    return parameter_gradient(backprop(fwd, cotangent, keep_bends=False))


def vjp_tangent(
    bp: Backprop,
    cotangent_dot: torch.Tensor,
    tangent: Params,
    dots: list[torch.Tensor | None],
) -> Params:
    """The derivative of backpropagation's gradient (`bp`, of the cotangent g) along a
    direction (its parameters `tangent`, its activation tangents `dots` from `jvp`), g moving
    by `cotangent_dot`: backpropagation differentiated once more, by hand. With g a loss's
    gradient in mu, this is the loss's Hessian-vector product on the network parameters."""
    fwd, bends = bp.fwd, bp.bends
    assert bends is not None, "backprop(..., keep_bends=True) keeps what this needs"
    out: Params = {}
    g_dot = cotangent_dot
    for layer in reversed(range(len(fwd.slopes))):
        slope, bend, delta, below = fwd.slopes[layer], bends[layer], bp.deltas[layer], dots[layer]
        if slope is not None and bend is not None:
            x_dot = dots[layer + 1]
            assert x_dot is not None
            g_dot = g_dot * slope - bend * x_dot
        weight_dot = g_dot.T @ fwd.xs[layer]
        out[f"w{layer}"] = weight_dot if below is None else torch.addmm(weight_dot, delta.T, below)
        out[f"b{layer}"] = g_dot.sum(0)
        if layer > 0:
            g_dot = torch.addmm(g_dot @ fwd.params[f"w{layer}"], delta, tangent[f"w{layer}"])
    return out


def _reduction_scale(config: PolicyConfig) -> float:
    return 1.0 if config.log_prob_reduction == "sum" else 1.0 / config.action_dim


def _log_std_free(params: Params) -> torch.Tensor:
    """1 where the log std is above its clamp (it moves the policy), 0 where it is held."""
    return (params["log_std"] >= MIN_LOG_STD).to(params["log_std"].dtype)


def fisher_product(config: PolicyConfig, fwd: Forward, v: Params) -> Params:
    """F v for F the Hessian of mean_t KL(pi_old || pi_phi) at phi = old (`fwd` at old):
    J_mu^T diag(c / (N sigma^2)) J_mu v on the network, 2c v on the log stds."""
    c = _reduction_scale(config)
    free = _log_std_free(fwd.params)
    ls = log_std(fwd.params)
    n = fwd.xs[0].shape[0]
    mu_dot = jvp(fwd, v)[-1]
    assert mu_dot is not None
    out = vjp(fwd, mu_dot * (c / n) * torch.exp(-2 * ls))
    out["log_std"] = 2 * c * free * v["log_std"]
    return out


@dataclass(frozen=True)
class PolicyGradientLoss:
    """L = -mean_t A_t log pi(a_t|s_t) at fixed parameters and data, as its Hessian needs it:
    residuals e = a - mu, precisions 1 / sigma^2, and backpropagation of dL/dmu.

    On D_i at theta it is the inner loss L_in_i; on D'_i at theta'_i, the policy that
    collected D'_i, it has the surrogate L_i's value and gradient there (the ratio is 1)."""

    backprop: Backprop  # of dL / dmu = -(c A / N) e / sigma^2
    weights: torch.Tensor  # c A_t / N, [N, 1]
    residuals: torch.Tensor  # e = a - mu(s), [N, action_dim]
    precision: torch.Tensor  # exp(-2 log_std), [action_dim]
    free: torch.Tensor  # the log stds' clamp mask


def policy_gradient_loss(
    config: PolicyConfig, params: Params, data: TaskData, keep_bends: bool = True
) -> PolicyGradientLoss:
    """keep_bends=False: for its gradient only (`hessian_product` needs the bends)."""
    fwd = forward(config, params, data.observations)
    weights = (_reduction_scale(config) / data.observations.shape[0]) * data.advantages[:, None]
    residuals = data.actions - fwd.xs[-1]
    precision = torch.exp(-2 * log_std(params))
    mean_gradient = -weights * residuals * precision
    bp = backprop(fwd, mean_gradient, keep_bends)
    return PolicyGradientLoss(bp, weights, residuals, precision, _log_std_free(params))


def loss_gradient(loss: PolicyGradientLoss) -> Params:
    """dL / dparams: backpropagation's weight gradients, and on the log stds
    -(c / N) sum_t A_t (e^2 / sigma^2 - 1)."""
    out = parameter_gradient(loss.backprop)
    e = loss.residuals
    out["log_std"] = -loss.free * (loss.weights * (e * e * loss.precision - 1)).sum(0)
    return out


def hessian_product(loss: PolicyGradientLoss, u: Params) -> Params:
    """Hess L u, the network and the log stds together:

    d(dL/dmu) = (c A / N)(mu_dot + 2 e ls_dot) / sigma^2,
    (Hu)_ls   = (2c / N) sum_t A_t (e mu_dot + e^2 ls_dot) / sigma^2.
    """
    dots = jvp(loss.backprop.fwd, u)
    mu_dot = dots[-1]
    assert mu_dot is not None
    ls_dot = loss.free * u["log_std"]
    e, weighted = loss.residuals, loss.weights * loss.precision
    cotangent_dot = weighted * (mu_dot + 2 * e * ls_dot)
    out = vjp_tangent(loss.backprop, cotangent_dot, u, dots)
    out["log_std"] = loss.free * (2 * weighted * e * (mu_dot + e * ls_dot)).sum(0)
    return out


def _flat_like(product: Params, like: Params) -> torch.Tensor:
    return flat(product[name] for name in like)


@dataclass(frozen=True)
class MetaTerms:
    """What the meta-gradient and the curvature need of one meta-update, computed once at
    theta. Per task: the inner loss at each inner step's parameters theta_0 = theta, ...,
    theta_{K-1} on D_i (None: first order, J = I), the same on every k-th step of D_i (the
    curvature's estimate; the same objects where k = 1), the surrogate L_i on D'_i at
    theta'_i = theta_K, and the policy there on (every k-th step of) D'_i."""

    theta: Params  # detached
    inner_lr: float
    inner: list[list[PolicyGradientLoss]] | None
    inner_estimate: list[list[PolicyGradientLoss]] | None
    surrogates: list[PolicyGradientLoss]
    fishers: list[Forward]

    def j(
        self, steps: list[PolicyGradientLoss] | None, u: torch.Tensor, transpose: bool = False
    ) -> torch.Tensor:
        """J u for J = d theta' / d theta = (I - lr Hess L_in(theta_{K-1})) ... (I - lr Hess
        L_in(theta_0)): the factors first to last; J^T u: last to first (each is symmetric).
        u itself where first order."""
        if steps is None:
            return u
        for loss in reversed(steps) if transpose else steps:
            hu = hessian_product(loss, unflatten(u, self.theta))
            u = u - self.inner_lr * _flat_like(hu, self.theta)
        return u


def _inner_losses(
    policy: PolicyConfig, theta: Params, data: TaskData, inner: InnerStep
) -> tuple[list[Params], list[PolicyGradientLoss]]:
    """theta_0 = theta, ..., theta_{K-1}, the parameters each inner step starts from, and the
    inner loss on D_i at each of them (whose gradient takes the step)."""
    starts, losses = [theta], [policy_gradient_loss(policy, theta, data)]
    for _ in range(inner.steps - 1):
        starts.append(_inner_step(starts[-1], losses[-1], inner.lr))
        losses.append(policy_gradient_loss(policy, starts[-1], data))
    return starts, losses


def _inner_step(params: Params, loss: PolicyGradientLoss, lr: float) -> Params:
    """params - lr * grad L_in(params), the loss at params given."""
    grad = loss_gradient(loss)
    return {name: p - lr * grad[name] for name, p in params.items()}


def meta_terms(
    policy: PolicyConfig,
    theta: Params,
    tasks: list[OuterTask],
    inner: InnerStep,
    subsample: int = 1,
) -> MetaTerms:
    with torch.no_grad():
        plain = {name: p.detach() for name, p in theta.items()}
        surrogates = [policy_gradient_loss(policy, t.old_params, t.post) for t in tasks]
        if subsample == 1:
            fishers = [loss.backprop.fwd for loss in surrogates]
        else:
            fishers = [
                forward(policy, t.old_params, every(t.post, subsample).observations) for t in tasks
            ]
        if inner.first_order:
            return MetaTerms(plain, inner.lr, None, None, surrogates, fishers)
        chains = [_inner_losses(policy, plain, t.pre, inner) for t in tasks]
        starts = [task_starts for task_starts, _ in chains]
        full = [losses for _, losses in chains]
        estimate = (
            full
            if subsample == 1
            else [
                [policy_gradient_loss(policy, start, every(t.pre, subsample)) for start in ts]
                for t, ts in zip(tasks, starts, strict=True)
            ]
        )
        return MetaTerms(plain, inner.lr, full, estimate, surrogates, fishers)


@torch.no_grad()
def meta_gradient(terms: MetaTerms, loss_weights: torch.Tensor) -> torch.Tensor:
    """grad_theta sum_i w_i L_i(theta'_i(theta)) = sum_i w_i J_i^T grad_phi L_i(phi) at
    phi = theta'_i: MAML's chain rule, with w_i = dJ/dL_i of the (weighted) objective."""
    total = torch.zeros_like(flat(terms.theta.values()))
    for i, outer_loss in enumerate(terms.surrogates):
        g = _flat_like(loss_gradient(outer_loss), terms.theta)
        steps = None if terms.inner is None else terms.inner[i]
        total += loss_weights[i] * terms.j(steps, g, transpose=True)
    return total


def kl_curvature_product(
    policy: PolicyConfig, terms: MetaTerms, damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """v -> (H + damping I) v with H = (1/T) sum_i J_i^T F_i J_i, the Hessian of
    mean_i KL_i(theta) at theta; with a subsample k, both Hessians estimated on every k-th
    step of D_i and D'_i (the curvature only shapes the step; the line search still checks
    the KL on every step)."""
    inner: list[list[PolicyGradientLoss] | None] = (
        [None] * len(terms.fishers) if terms.inner_estimate is None else [*terms.inner_estimate]
    )

    @torch.no_grad()
    def product(v: torch.Tensor) -> torch.Tensor:
        total = torch.zeros_like(v)
        for steps, fwd in zip(inner, terms.fishers, strict=True):
            jv = unflatten(terms.j(steps, v), terms.theta)
            fjv = _flat_like(fisher_product(policy, fwd, jv), terms.theta)
            total += terms.j(steps, fjv, transpose=True)
        return total / len(terms.fishers) + damping * v

    return product


@torch.no_grad()
def outer_values(
    policy: PolicyConfig, theta: Params, tasks: list[OuterTask], inner: InnerStep
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_i(theta) and KL_i(theta) of every task, [T] each, as values (the line search's):
    theta'_i by the inner steps' gradients by hand, then one forward on D'_i for both."""
    losses, kls = [], []
    for task in tasks:
        adapted = theta
        for _ in range(inner.steps):
            loss = policy_gradient_loss(policy, adapted, task.pre, keep_bends=False)
            adapted = _inner_step(adapted, loss, inner.lr)
        mean, ls = forward(policy, adapted, task.post.observations).xs[-1], log_std(adapted)
        new_log_prob = gaussian_log_prob(policy, mean, ls, task.post.actions)
        losses.append(surrogate(new_log_prob, task.old_log_prob, task.post.advantages))
        kl = gaussian_kl(policy, task.old_mean, log_std(task.old_params), mean, ls)
        kls.append(kl.mean())
    return torch.stack(losses), torch.stack(kls)
