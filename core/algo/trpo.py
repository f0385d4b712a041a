"""TRPO as the meta-optimizer: Hessian-vector products of the KL, conjugate gradient, and a
backtracking line search (docs/ALGORITHM.md, step 6).

    s = CG(H, g),  d = s * sqrt(2 max_kl / s^T H s),
    try theta - meta_lr * backtrack^k * d for k = 0..ls_max_steps-1,
    accept the first with J_new < J_old and KL <= max_kl; otherwise keep theta.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch

from core.algo.policy import flat

Vector = torch.Tensor
Curvature = Literal["exact", "gauss-newton"]


@dataclass(frozen=True)
class TrpoConfig:
    max_kl: float  # the trust region: mean KL allowed per step
    step_scale: float  # meta_lr: scales every step
    backtrack_ratio: float
    line_search_steps: int
    cg_iters: int
    cg_damping: float
    curvature: Curvature  # how CG multiplies by the KL's Hessian (core/algo/maml.py)
    curvature_subsample: int  # gauss-newton: the Hessians on every k-th step


def hessian_vector_product(
    kl: torch.Tensor, params: list[torch.Tensor], damping: float
) -> Callable[[Vector], Vector]:
    """v -> (H + damping I) v, H the Hessian of `kl` w.r.t. `params` (Pearlmutter's trick)."""
    grads = torch.autograd.grad(kl, params, create_graph=True)
    flat_grad = flat(grads)

    def product(v: Vector) -> Vector:
        hv = torch.autograd.grad(flat_grad @ v, params, retain_graph=True)
        return flat(hv).detach() + damping * v

    return product


def conjugate_gradient(
    matvec: Callable[[Vector], Vector], b: Vector, iters: int, residual_tol: float = 1e-10
) -> Vector:
    """Approximately solve A x = b for symmetric positive-definite A given only x -> A x."""
    x = torch.zeros_like(b)
    r = b.clone()
    p = b.clone()
    r_dot = r @ r
    for _ in range(iters):
        if r_dot < residual_tol:
            break
        ap = matvec(p)
        alpha = r_dot / (p @ ap)
        x = x + alpha * p
        r = r - alpha * ap
        new_r_dot = r @ r
        p = r + (new_r_dot / r_dot) * p
        r_dot = new_r_dot
    return x


@dataclass
class LineSearchResult:
    theta: Vector
    step: int  # accepted backtracking index k, -1 if nothing was accepted
    loss: float
    kl: float
    extras: object  # whatever the evaluation returned with the accepted (or old) point


Evaluation = tuple[float, float, object]  # (loss, kl, extras) at a flat parameter vector


def backtracking_line_search(
    evaluate: Callable[[Vector], Evaluation],
    theta: Vector,
    full_step: Vector,
    loss_before: float,
    extras_before: object,
    max_kl: float,
    step_scale: float,
    backtrack_ratio: float,
    max_steps: int,
) -> LineSearchResult:
    for k in range(max_steps):
        candidate = theta - step_scale * backtrack_ratio**k * full_step
        loss, kl, extras = evaluate(candidate)
        if loss < loss_before and kl <= max_kl:
            return LineSearchResult(candidate, k, loss, kl, extras)
    return LineSearchResult(theta, -1, loss_before, 0.0, extras_before)


def natural_gradient_step(
    gradient: Vector, hvp: Callable[[Vector], Vector], max_kl: float, cg_iters: int
) -> Vector:
    """The full TRPO step d = s sqrt(2 max_kl / s^T H s) with s = H^-1 g by CG."""
    direction = conjugate_gradient(hvp, gradient, cg_iters)
    curvature = direction @ hvp(direction)
    if not torch.isfinite(curvature) or curvature <= 0:
        return torch.zeros_like(direction)
    return direction * torch.sqrt(2 * max_kl / curvature)
