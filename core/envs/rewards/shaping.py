"""metaworld.utils.reward_utils and the Sawyer base env's shared reward terms, over K envs.

The same arithmetic as Meta-World's, element by element, with every `if` on a per-env
number as an `np.where` (or a branch taken only when all K agree)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from core.envs.rewards.definition import Episode

if TYPE_CHECKING:
    from core.envs.rewards.frame import Frame


LONG_TAIL_SCALE = np.sqrt(1 / 0.1 - 1)  # reward_utils' long_tail at value_at_margin 0.1
GAUSSIAN_SCALE = np.sqrt(-2 * np.log(0.1))  # and its gaussian


def tolerance(
    x: np.ndarray,
    bounds: tuple[float, float],
    margin: np.ndarray | float,
    sigmoid: str = "long_tail",
) -> np.ndarray:
    """reward_utils.tolerance: 1 inside `bounds`, falling off over `margin` outside.

    Meta-World's distance outside the bounds, `where(x < lower, lower - x, x - upper)`, is
    the larger of the two there, and inside the bounds both are at most 0; so
    `max(lower - x, x - upper, 0)` is that distance outside and 0 inside, where either
    sigmoid is exactly 1: the same numbers without a `where`. A zero margin (0 outside the
    bounds) takes the `where`s, as Meta-World does."""
    lower, upper = bounds
    outside = np.maximum(np.maximum(lower - x, x - upper), 0.0)
    if not _all_nonzero(margin):  # some margin is 0: its rows are 0 outside the bounds
        safe = np.where(margin == 0, 1.0, margin)
        value = _sigmoid(outside / safe, sigmoid)
        return np.where(margin == 0, np.where(outside > 0, 0.0, 1.0), value)
    return _sigmoid(outside / margin, sigmoid)


def _all_nonzero(values: np.ndarray | float) -> bool:
    return bool(values.all()) if isinstance(values, np.ndarray) else values != 0


def _sigmoid(d: np.ndarray, sigmoid: str) -> np.ndarray:
    if sigmoid == "long_tail":
        value: np.ndarray = 1 / ((d * LONG_TAIL_SCALE) ** 2 + 1)
    elif sigmoid == "gaussian":
        value = np.exp(-0.5 * (d * GAUSSIAN_SCALE) ** 2)
    else:
        raise ValueError(f"sigmoid {sigmoid!r} is not used by a covered class")
    return value


def hamacher_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """reward_utils.hamacher_product: a b / (a + b - a b), 0 where the denominator is 0."""
    ab = a * b
    denominator = a + b - ab
    if _all_nonzero(denominator):  # a, b in [0, 1]: it is 0 only where both are
        quotient: np.ndarray = ab / denominator
        return quotient
    positive = denominator > 0
    product: np.ndarray = np.where(positive, ab / np.where(positive, denominator, 1), 0.0)
    return product


def mixed(narrow: np.ndarray, expression: Callable[..., np.ndarray], *operands: Any) -> np.ndarray:
    """`expression` of the operands, in float32 on the rows where Meta-World computes it in
    float32.

    Meta-World computes its rewards on Python floats, except where the action's float32
    gripper effort enters: NumPy then casts each Python float it meets to float32 and goes on
    in float32 (`hamacher_product(caging, gripping)` is a float32 when `gripping` is the
    effort). Those rows (`narrow`) are computed here the same way: every operand rounded to
    float32, and each operation in float32. An operand that is a Python float there is a
    float64 here, computed before it meets the float32, as there.
    """
    wide = expression(*operands)
    if not narrow.any():
        return wide
    narrowed = expression(*(np.asarray(o).astype(np.float32) for o in operands))
    result: np.ndarray = np.where(narrow, narrowed.astype(np.float64), wide)
    return result


def caging_reward(
    frame: Frame,
    actions: np.ndarray,
    obj: np.ndarray,
    ep: Episode,
    *,
    obj_radius: float,
    pad_success_thresh: float,
    xz_thresh: float,
    desired_gripper_effort: float = 1.0,
    high_density: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """SawyerXYZEnv._gripper_caging_reward (its medium density is used by no covered class).
    Its xz margin, norm(obj_init_pos[xz] - init_tcp[xz]) - xz_thresh, is `caging_xz_margin`.
    Returns the reward and the rows Meta-World computes it in float32 (`mixed`)."""
    pad_y_lr = frame.pads_y
    pad_to_obj_lr = np.abs(pad_y_lr - obj[:, 1:2])
    pad_to_objinit_lr = np.abs(pad_y_lr - ep["obj_init_pos"][:, 1:2])
    caging_lr_margin = np.abs(pad_to_objinit_lr - pad_success_thresh)
    caging_lr = tolerance(pad_to_obj_lr, (obj_radius, pad_success_thresh), caging_lr_margin)
    caging_y = hamacher_product(caging_lr[:, 0], caging_lr[:, 1])
    tcp = frame.tcp_center
    caging_xz = tolerance(xz_distance(tcp, obj), (0, xz_thresh), ep["caging_xz_margin"])
    effort = actions[:, 3]
    gripper_closed = np.minimum(np.maximum(0, effort), desired_gripper_effort)
    gripper_closed = gripper_closed / desired_gripper_effort
    caging = hamacher_product(caging_y, caging_xz)
    narrow = gripping_in_float32(caging, effort)
    gripping = np.where(caging > 0.97, gripper_closed, 0.0)
    caging_and_gripping = mixed(narrow, hamacher_product, caging, gripping)
    if high_density:
        caging_and_gripping = mixed(narrow, lambda g, c: (g + c) / 2, caging_and_gripping, caging)
    return caging_and_gripping, narrow


def xz_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """norm(a[xz] - b[xz]), xz = [0, 2]; also Meta-World's norm of the two with y zeroed,
    whose 0 * 0 adds nothing."""
    dx, dz = a[:, 0] - b[:, 0], a[:, 2] - b[:, 2]
    distance: np.ndarray = np.sqrt(dx * dx + dz * dz)
    return distance


def gripping_in_float32(caging: np.ndarray, effort: np.ndarray) -> np.ndarray:
    """The rows where Meta-World's caging reward grips with the float32 effort (a positive
    effort, once caging passes 0.97), and from there on computes in float32."""
    narrow: np.ndarray = (caging > 0.97) & (effort > 0) & (effort.dtype == np.float32)
    return narrow


def caging_xz_margin(xz_thresh: float) -> Callable[[Any], dict[str, float]]:
    def margin(env: Any) -> dict[str, float]:
        xz = [0, 2]
        value = np.linalg.norm(env.obj_init_pos[xz] - env.init_tcp[xz]) - xz_thresh
        return {"caging_xz_margin": float(value)}

    return margin


def in_place_margin(env: Any) -> dict[str, float]:
    return {"in_place_margin": float(np.linalg.norm(env.obj_init_pos - env._target_pos))}
