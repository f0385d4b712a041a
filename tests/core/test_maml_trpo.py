import pytest
import torch

from core.algo.maml import (
    InnerStep,
    OuterTask,
    TaskData,
    adapt,
    outer_losses_and_kls,
    outer_task,
)
from core.algo.policy import PolicyConfig, flat, flatten, init_params, unflatten
from core.algo.trpo import (
    backtracking_line_search,
    conjugate_gradient,
    hessian_vector_product,
    natural_gradient_step,
)

TINY = PolicyConfig(hidden_sizes=(3,), obs_dim=2, action_dim=2)
INNER = InnerStep(lr=0.5, steps=1, first_order=False)


def inner(first_order: bool, steps: int = INNER.steps) -> InnerStep:
    """K steps of lr / K: about as far as one step goes (at 0.5 each, three steps on this
    random data drive a log std to -1e7 and the log-probabilities to -1e24)."""
    return InnerStep(INNER.lr / steps, steps, first_order)


def tiny_tasks(
    n_tasks: int = 2, n_steps: int = 6, policy: PolicyConfig = TINY, inner_steps: int = 1
) -> tuple[dict, list[OuterTask]]:
    torch.manual_seed(0)
    theta = init_params(policy, seed=0, dtype=torch.float64)
    theta["log_std"] = torch.tensor([-0.3, 0.2], dtype=torch.float64)
    tasks = []
    for _ in range(n_tasks):
        pre = TaskData(
            torch.randn(n_steps, 2, dtype=torch.float64),
            torch.randn(n_steps, 2, dtype=torch.float64),
            torch.randn(n_steps, dtype=torch.float64),
        )
        post = TaskData(
            torch.randn(n_steps, 2, dtype=torch.float64),
            torch.randn(n_steps, 2, dtype=torch.float64),
            torch.randn(n_steps, dtype=torch.float64),
        )
        leaves = {k: v.clone().requires_grad_() for k, v in theta.items()}
        adapted = adapt(policy, leaves, pre, inner(False, inner_steps), False)
        old = {k: v.detach() for k, v in adapted.items()}
        tasks.append(outer_task(policy, pre, post, old))
    return theta, tasks


def meta_objective(vector: torch.Tensor, like: dict, tasks: list[OuterTask], first_order: bool):
    theta = unflatten(vector, like)
    losses, _ = outer_losses_and_kls(TINY, theta, tasks, inner(first_order))
    return losses.mean()


def test_second_order_meta_gradient_matches_finite_differences_and_first_order_differs():
    theta, tasks = tiny_tasks()
    x = flatten(theta).clone().requires_grad_()
    exact = torch.autograd.grad(meta_objective(x, theta, tasks, first_order=False), x)[0]
    first = torch.autograd.grad(meta_objective(x, theta, tasks, first_order=True), x)[0]

    eps = 1e-6
    numeric = torch.zeros_like(exact)
    for j in range(x.numel()):
        e = torch.zeros_like(exact)
        e[j] = eps
        plus = meta_objective((x + e).detach().requires_grad_(), theta, tasks, True)
        minus = meta_objective((x - e).detach().requires_grad_(), theta, tasks, True)
        numeric[j] = (plus - minus) / (2 * eps)
    assert torch.allclose(exact, numeric, rtol=1e-5, atol=1e-7)
    assert not torch.allclose(first, numeric, rtol=1e-3, atol=1e-5)


def test_kl_hessian_vector_product_equals_full_hessian_product():
    theta, tasks = tiny_tasks()
    x = flatten(theta).clone().requires_grad_()

    def mean_kl(v):
        _, kls = outer_losses_and_kls(TINY, unflatten(v, theta), tasks, INNER)
        return kls.mean()

    # Away from theta the KL Hessian is not the Fisher matrix, a stronger check of the product.
    point = (x + 0.1 * torch.randn_like(x)).detach().requires_grad_()
    hessian = torch.autograd.functional.hessian(mean_kl, point.detach())
    v = torch.randn_like(x)
    hvp = hessian_vector_product(mean_kl(point), [point], damping=0.0)
    assert torch.allclose(hvp(v), hessian @ v, rtol=1e-6, atol=1e-9)
    damped = hessian_vector_product(mean_kl(point), [point], damping=0.1)
    assert torch.allclose(damped(v), hessian @ v + 0.1 * v, rtol=1e-6, atol=1e-9)


def test_conjugate_gradient_solves_an_spd_system():
    torch.manual_seed(3)
    m = torch.randn(6, 6, dtype=torch.float64)
    a = m @ m.T + 6 * torch.eye(6, dtype=torch.float64)
    b = torch.randn(6, dtype=torch.float64)
    x = conjugate_gradient(lambda v: a @ v, b, iters=6)
    assert torch.allclose(a @ x, b, atol=1e-8)
    assert not torch.allclose(a @ conjugate_gradient(lambda v: a @ v, b, iters=1), b, atol=1e-3)


def test_natural_gradient_step_meets_the_kl_bound_quadratically():
    a = torch.diag(torch.tensor([1.0, 4.0], dtype=torch.float64))
    g = torch.tensor([1.0, 1.0], dtype=torch.float64)
    d = natural_gradient_step(g, lambda v: a @ v, max_kl=0.01, cg_iters=10)
    assert torch.isclose(0.5 * d @ a @ d, torch.tensor(0.01, dtype=torch.float64))


def quadratic(center: float, kl_scale: float):
    def evaluate(v: torch.Tensor):
        return float(((v - center) ** 2).sum()), float(kl_scale * (v**2).sum()), None

    return evaluate


def test_line_search_accepts_only_improving_steps_within_the_kl_bound():
    theta = torch.zeros(2, dtype=torch.float64)
    step = -torch.ones(2, dtype=torch.float64) * 4  # overshoots the minimum at 1
    evaluate = quadratic(center=1.0, kl_scale=0.01)
    seen = []

    def recording(v):
        out = evaluate(v)
        seen.append(out)
        return out

    loss0 = evaluate(theta)[0]
    result = backtracking_line_search(
        recording,
        theta,
        step,
        loss0,
        None,
        max_kl=0.02,
        step_scale=1.0,
        backtrack_ratio=0.5,
        max_steps=10,
    )
    assert result.step >= 0
    assert result.loss < loss0 and result.kl <= 0.02
    # Every earlier candidate was rejected for raising the loss or exceeding max_kl.
    for loss, kl, _ in seen[:-1]:
        assert loss >= loss0 or kl > 0.02
    assert torch.allclose(result.theta, theta - 0.5**result.step * step)


def test_line_search_keeps_theta_when_nothing_fits():
    theta = torch.tensor([1.0, 1.0], dtype=torch.float64)  # already at the minimum
    result = backtracking_line_search(
        quadratic(1.0, 0.0),
        theta,
        torch.ones(2),
        0.0,
        "old",
        max_kl=0.01,
        step_scale=1.0,
        backtrack_ratio=0.5,
        max_steps=5,
    )
    assert result.step == -1 and torch.equal(result.theta, theta) and result.extras == "old"
    far = backtracking_line_search(
        quadratic(-100.0, 1e3),
        torch.zeros(2),
        torch.ones(2) * 50,
        quadratic(-100.0, 1e3)(torch.zeros(2))[0],
        None,
        max_kl=1e-9,
        step_scale=1.0,
        backtrack_ratio=0.5,
        max_steps=5,
    )
    assert far.step == -1 and torch.equal(far.theta, torch.zeros(2))


POLICY_SHAPES = pytest.mark.parametrize(
    ("policy", "steps"),
    [
        (TINY, 1),
        (PolicyConfig(hidden_sizes=(4, 3), obs_dim=2, action_dim=2, output_tanh=True), 1),
        (PolicyConfig(hidden_sizes=(3,), obs_dim=2, action_dim=2, log_prob_reduction="mean"), 1),
        (PolicyConfig(hidden_sizes=(4, 3), obs_dim=2, action_dim=2), 3),
    ],
    ids=["one-layer", "two-layers-tanh-out", "mean-reduction", "three-inner-steps"],
)


@POLICY_SHAPES
def test_the_gauss_newton_curvature_equals_pearlmutters_product_and_subsampling_is_close(
    policy: PolicyConfig, steps: int
):
    """J^T F J multiplied out by hand (core/algo/curvature.py) is the Hessian that autograd gets
    by differentiating the KL twice through the adaptation steps, to float64 rounding."""
    from core.algo.curvature import kl_curvature_product, meta_terms

    theta, tasks = tiny_tasks(n_tasks=3, n_steps=400, policy=policy, inner_steps=steps)
    for first_order in (False, True):
        leaves = {k: v.clone().requires_grad_() for k, v in theta.items()}
        _, kls = outer_losses_and_kls(policy, leaves, tasks, inner(first_order, steps))
        exact = hessian_vector_product(kls.mean(), list(leaves.values()), 1e-5)
        terms = meta_terms(policy, leaves, tasks, inner(first_order, steps))
        gn = kl_curvature_product(policy, terms, 1e-5)
        for seed in range(3):
            v = torch.randn(flatten(theta).numel(), generator=torch.Generator().manual_seed(seed))
            v = v.double()
            assert torch.allclose(gn(v), exact(v), rtol=1e-9, atol=1e-12)
        half = kl_curvature_product(
            policy, meta_terms(policy, leaves, tasks, inner(first_order, steps), 2), 1e-5
        )
        v = torch.ones(flatten(theta).numel(), dtype=torch.float64)
        gap = float((half(v) - exact(v)).norm() / exact(v).norm())
        # An estimate of the same matrix, not the matrix; each inner step's factor adds to
        # the estimate's noise.
        assert 0 < gap < 0.5 * steps


@POLICY_SHAPES
def test_the_meta_gradient_by_hand_equals_autograds_through_the_adaptation(
    policy: PolicyConfig, steps: int
):
    """sum_i w_i J_i grad L_i(theta'_i) is the gradient of the weighted objective that
    autograd takes through the inner step (second order) or past it (first order), whatever
    the subsample of the curvature's estimate."""
    from core.algo.curvature import meta_gradient, meta_terms

    theta, tasks = tiny_tasks(n_tasks=3, n_steps=50, policy=policy, inner_steps=steps)
    w = torch.tensor([0.5, 0.2, 0.3], dtype=torch.float64)
    for first_order in (False, True):
        leaves = {k: v.clone().requires_grad_() for k, v in theta.items()}
        losses, _ = outer_losses_and_kls(policy, leaves, tasks, inner(first_order, steps))
        want = flat(torch.autograd.grad(w @ losses, list(leaves.values())))
        for subsample in (1, 3):
            got = meta_gradient(
                meta_terms(policy, leaves, tasks, inner(first_order, steps), subsample), w
            )
            assert torch.allclose(got, want, rtol=1e-9, atol=1e-12)
        if not first_order:
            first = meta_gradient(meta_terms(policy, leaves, tasks, inner(True, steps)), w)
            assert not torch.allclose(first, want, rtol=1e-3)  # the chain rule matters


@POLICY_SHAPES
def test_the_line_searchs_values_by_hand_equal_autograds(policy: PolicyConfig, steps: int):
    """L_i and KL_i at a trial theta (`outer_values`, no autograd) are the values autograd
    computes through the adaptation, at theta (KL 0) and away from it."""
    from core.algo.curvature import outer_values

    theta, tasks = tiny_tasks(n_tasks=3, n_steps=400, policy=policy, inner_steps=steps)
    direction = torch.randn(flatten(theta).numel(), generator=torch.Generator().manual_seed(1))
    for scale in (0.0, 0.01):
        trial = unflatten(flatten(theta) + scale * direction.double(), theta)
        leaves = {k: v.clone().requires_grad_() for k, v in trial.items()}
        want_losses, want_kls = outer_losses_and_kls(policy, leaves, tasks, inner(True, steps))
        losses, kls = outer_values(policy, trial, tasks, inner(False, steps))
        assert torch.allclose(losses, want_losses.detach(), rtol=1e-9, atol=1e-12)
        assert torch.allclose(kls, want_kls.detach(), rtol=1e-9, atol=1e-14)
        assert (kls.abs().max() < 1e-14) == (scale == 0.0)
