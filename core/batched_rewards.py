"""Meta-World's observations, rewards and success checks, written over K envs at once.

Each covered class is a `ClassDefinition`: what its step reads from MuJoCo (`Reads`), where
its object's position and quaternion come from (`_get_pos_objects`, `_get_quat_objects`),
what its reward needs from each episode's reset (`Episode`, computed with Meta-World's own
scalar code from the env after its reset), and its `evaluate_state`: Meta-World's
`compute_reward` and success check (the v2 rewards, Meta-World's default), with every `if`
on a per-env number as an `np.where` over K. The names follow Meta-World's, so each
function reads beside the method it restates (metaworld/envs/sawyer_*_v3.py, 3.1.1).

Only the `success` entry of Meta-World's info comes out: it is the one this project reads.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from core.batched_env import Frame

Episode = dict[str, np.ndarray]
"""Per-episode constants over K, by Meta-World's attribute names: `obj_init_pos` is (K, 3)."""


@dataclass(frozen=True)
class Reads:
    """The bodies, sites and geoms a class reads besides the Sawyer's own."""

    bodies: tuple[str, ...] = ()
    sites: tuple[str, ...] = ()
    geoms: tuple[str, ...] = ()  # their positions and rotation matrices
    body_quaternions: bool = False  # the bodies' quaternions too (xquat)
    site_matrices: bool = False  # the sites' rotation matrices too (site_xmat)
    joints: tuple[str, ...] = ()  # hinge or slide joints whose position the reward reads


@dataclass(frozen=True)
class ClassDefinition:
    reads: Reads
    observe_object: Callable[[Frame], tuple[np.ndarray, np.ndarray]]
    """(K, 3) position and (K, 4) quaternion of the task's object, as the observation has them."""
    evaluate: Callable[[Frame, np.ndarray, np.ndarray, Episode], tuple[np.ndarray, np.ndarray]]
    """(frame, obs (K, 39), actions (K, 4), episode) -> rewards (K,), success (K,) bool."""
    constants: tuple[str, ...] = field(default=())
    """The env attributes the reward reads after each reset (Meta-World's names)."""
    derived: Callable[[Any], dict[str, float]] | None = None
    """Per-env constants Meta-World recomputes each step from fixed numbers (its margins)."""
    single_reset: bool = False
    """Whether a reset may skip Meta-World's first, redone `reset_model` (BatchedEnvs): where
    `reset_model` moves no body of the model, so the second call's hand reset runs on the
    same model with or without the first. Classes that move a body there (a door, a drawer,
    a shelf) keep both calls: their hand reset runs beside the body where the first call put
    it."""

    def episode(self, envs: list[Any]) -> Episode:
        """This episode's constants over K, read from the envs just after their reset."""
        per_env = [
            {name: _constant(env, name) for name in self.constants}
            | ({k: np.float64(v) for k, v in self.derived(env).items()} if self.derived else {})
            for env in envs
        ]
        return {name: np.stack([values[name] for values in per_env]) for name in per_env[0]}


def _constant(env: Any, name: str) -> np.ndarray:
    """An env attribute that holds for the episode; refused where it is a view of MjData,
    which moves with the state (Meta-World keeps some such "initial" positions)."""
    value = np.asarray(getattr(env, name))
    data = env.data
    for state in (data.xpos, data.site_xpos, data.geom_xpos, data.qpos):
        if np.shares_memory(value, state):
            raise ValueError(f"{name} is a view of MjData, not a constant of the episode")
    return value.astype(np.float64)


# Vectorised forms of metaworld.utils.reward_utils: the same arithmetic, element by element.


def norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (np.linalg.norm of each row)."""
    squares = v * v
    total: np.ndarray = squares[..., 0]
    for i in range(1, v.shape[-1]):
        total = total + squares[..., i]
    root: np.ndarray = np.sqrt(total)
    return root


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


def _quaternion_cases(m: np.ndarray, trace: np.ndarray) -> tuple[Callable[[], np.ndarray], ...]:
    """SciPy's four candidates (x, y, z, w) from a (K, 9) row-major matrix, each as SciPy
    writes it: one for each diagonal entry, and one for the trace."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m.T
    return (
        lambda: np.stack((1 - trace + 2 * m00, m10 + m01, m20 + m02, m21 - m12), axis=1),
        lambda: np.stack((m10 + m01, 1 - trace + 2 * m11, m21 + m12, m02 - m20), axis=1),
        lambda: np.stack((m20 + m02, m21 + m12, 1 - trace + 2 * m22, m10 - m01), axis=1),
        lambda: np.stack((m21 - m12, m02 - m20, m10 - m01, 1 + trace), axis=1),
    )


def scipy_quaternion(matrix: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of (K, 9) rotation matrices by SciPy's `from_matrix` algorithm (Markley's:
    the candidate of the largest of the diagonal and the trace), which Meta-World calls."""
    m = matrix.reshape(-1, 9)
    trace = m[:, 0] + m[:, 4] + m[:, 8]
    choice = np.argmax(np.stack((m[:, 0], m[:, 4], m[:, 8], trace), axis=1), axis=1)
    cases = _quaternion_cases(m, trace)
    first = int(choice[0])
    if (choice == first).all():  # the usual case: one rotation's K copies, near each other
        quat = cases[first]()
    else:
        quat = np.stack([case() for case in cases])[choice, np.arange(len(m))]
    normalised: np.ndarray = quat / norm(quat)[:, None]
    return normalised


def _object_geom(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    """The body "obj" and the rotation of its geom "objGeom" (reach, push, pick-place, ...)."""
    return frame.body("obj"), frame.geom_quaternion("objGeom")


def _caging_reward(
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
    caging_xz = tolerance(_xz_distance(tcp, obj), (0, xz_thresh), ep["caging_xz_margin"])
    effort = actions[:, 3]
    gripper_closed = np.minimum(np.maximum(0, effort), desired_gripper_effort)
    gripper_closed = gripper_closed / desired_gripper_effort
    caging = hamacher_product(caging_y, caging_xz)
    narrow = _gripping_in_float32(caging, effort)
    gripping = np.where(caging > 0.97, gripper_closed, 0.0)
    caging_and_gripping = mixed(narrow, hamacher_product, caging, gripping)
    if high_density:
        caging_and_gripping = mixed(narrow, lambda g, c: (g + c) / 2, caging_and_gripping, caging)
    return caging_and_gripping, narrow


def _xz_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """norm(a[xz] - b[xz]), xz = [0, 2]; also Meta-World's norm of the two with y zeroed,
    whose 0 * 0 adds nothing."""
    dx, dz = a[:, 0] - b[:, 0], a[:, 2] - b[:, 2]
    distance: np.ndarray = np.sqrt(dx * dx + dz * dz)
    return distance


def _gripping_in_float32(caging: np.ndarray, effort: np.ndarray) -> np.ndarray:
    """The rows where Meta-World's caging reward grips with the float32 effort (a positive
    effort, once caging passes 0.97), and from there on computes in float32."""
    narrow: np.ndarray = (caging > 0.97) & (effort > 0) & (effort.dtype == np.float32)
    return narrow


def _caging_xz_margin(xz_thresh: float) -> Callable[[Any], dict[str, float]]:
    def margin(env: Any) -> dict[str, float]:
        xz = [0, 2]
        value = np.linalg.norm(env.obj_init_pos[xz] - env.init_tcp[xz]) - xz_thresh
        return {"caging_xz_margin": float(value)}

    return margin


# reach-v3 (SawyerReachEnvV3)


def _reach(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    tcp_to_target = norm(frame.tcp_center - ep["_target_pos"])
    in_place = tolerance(tcp_to_target, (0, 0.05), ep["in_place_margin"])
    return 10 * in_place, tcp_to_target <= 0.05


def _reach_margins(env: Any) -> dict[str, float]:
    return {"in_place_margin": float(np.linalg.norm(env.hand_init_pos - env._target_pos))}


# push-v3 (SawyerPushEnvV3)

PUSH_TARGET_RADIUS = 0.05


def _push(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    obj = obs[:, 4:7]
    tcp_opened = obs[:, 3]
    tcp_to_obj = norm(obj - frame.tcp_center)
    target_to_obj = norm(obj - ep["_target_pos"])
    in_place = tolerance(target_to_obj, (0, PUSH_TARGET_RADIUS), ep["target_to_obj_init"])
    object_grasped, narrow = _caging_reward(
        frame, actions, obj, ep, obj_radius=0.015, pad_success_thresh=0.05, xz_thresh=0.005,
        high_density=True,
    )  # fmt: skip
    reward = 2 * object_grasped
    near = (tcp_to_obj < 0.02) & (tcp_opened > 0)
    bonus = mixed(narrow, lambda r, p: r + ((1.0 + r) + p), reward, 5.0 * in_place)
    reward = np.where(near, bonus, reward)
    reward = np.where(target_to_obj < PUSH_TARGET_RADIUS, 10.0, reward)
    return reward, target_to_obj <= PUSH_TARGET_RADIUS


def _push_margins(env: Any) -> dict[str, float]:
    return {
        "target_to_obj_init": float(np.linalg.norm(env.obj_init_pos - env._target_pos)),
        **_caging_xz_margin(0.005)(env),
    }


# pick-place-v3 (SawyerPickPlaceEnvV3, with its own caging reward)


def _pick_place_caging(
    frame: Frame, actions: np.ndarray, obj: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    pad_success_margin, x_z_success_margin, obj_radius = 0.05, 0.005, 0.015
    tcp = frame.tcp_center
    delta_object_y_left_pad = frame.body("leftpad")[:, 1] - obj[:, 1]
    delta_object_y_right_pad = obj[:, 1] - frame.body("rightpad")[:, 1]
    # Meta-World's init_left_pad and init_right_pad are views of MjData (get_body_com), so
    # they hold the pads' current positions, not those at reset.
    right_caging_margin = np.abs(np.abs(obj[:, 1] - frame.body("rightpad")[:, 1]) - 0.05)
    left_caging_margin = np.abs(np.abs(obj[:, 1] - frame.body("leftpad")[:, 1]) - 0.05)
    bounds = (obj_radius, pad_success_margin)
    right_caging = tolerance(delta_object_y_right_pad, bounds, right_caging_margin)
    left_caging = tolerance(delta_object_y_left_pad, bounds, left_caging_margin)
    y_caging = hamacher_product(left_caging, right_caging)
    # Meta-World zeroes y (tcp + [0, -tcp_y, 0]), which leaves x and z as they are.
    tcp_obj_norm_x_z = _xz_distance(tcp, obj)
    x_z_caging = tolerance(tcp_obj_norm_x_z, (0, x_z_success_margin), ep["tcp_obj_x_z_margin"])
    effort = actions[:, 3]
    gripper_closed = np.minimum(np.maximum(0, effort), 1)
    caging = hamacher_product(y_caging, x_z_caging)
    narrow = _gripping_in_float32(caging, effort)
    gripping = np.where(caging > 0.97, gripper_closed, 0.0)
    caging_and_gripping = mixed(narrow, hamacher_product, caging, gripping)
    return mixed(narrow, lambda g, c: (g + c) / 2, caging_and_gripping, caging), narrow


def _pick_place(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    target_radius = 0.05
    obj = obs[:, 4:7]
    tcp_opened = obs[:, 3]
    obj_to_target = norm(obj - ep["_target_pos"])
    tcp_to_obj = norm(obj - frame.tcp_center)
    in_place = tolerance(obj_to_target, (0, target_radius), ep["in_place_margin"])
    object_grasped, narrow = _pick_place_caging(frame, actions, obj, ep)
    reward = mixed(narrow, hamacher_product, object_grasped, in_place)
    lifted = (tcp_to_obj < 0.02) & (tcp_opened > 0) & (obj[:, 2] - 0.01 > ep["obj_init_pos"][:, 2])
    reward = np.where(lifted, mixed(narrow, np.add, reward, 1.0 + 5.0 * in_place), reward)
    reward = np.where(obj_to_target < target_radius, 10.0, reward)
    return reward, obj_to_target <= 0.07


def _pick_place_margins(env: Any) -> dict[str, float]:
    init_obj_x_z = env.obj_init_pos + np.array([0.0, -env.obj_init_pos[1], 0.0])
    init_tcp_x_z = env.init_tcp + np.array([0.0, -env.init_tcp[1], 0.0])
    return {
        "in_place_margin": float(np.linalg.norm(env.obj_init_pos - env._target_pos)),
        "tcp_obj_x_z_margin": float(np.linalg.norm(init_obj_x_z - init_tcp_x_z, ord=2) - 0.005),
    }


# door-open-v3 (SawyerDoorEnvV3) and door-close-v3 (SawyerDoorCloseEnvV3)


def _door_handle(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    return frame.geom("handle"), frame.geom_quaternion("handle")


def _door_open(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    theta = frame.joint("doorjoint")
    # _reward_grab_effort: the float32 effort's arithmetic stays in float32, as there.
    reward_grab = ((np.clip(actions[:, 3], -1, 1) + 1.0) / 2.0).astype(np.float64)
    # _reward_pos
    hand = obs[:, :3]
    door = obs[:, 4:7] + np.array([-0.05, 0, 0])
    threshold = 0.12
    radius = norm(hand[:, :2] - door[:, :2])
    above = radius > threshold
    floor = np.where(above, 0.04 * np.log(np.where(above, radius - threshold, 1.0)) + 0.4, 0.0)
    below_floor = tolerance(floor - hand[:, 2], (0.0, 0.01), floor / 2.0)
    above_floor = np.where(hand[:, 2] >= floor, 1.0, below_floor)
    in_place = tolerance(
        norm(hand - door - np.array([0.05, 0.03, -0.01])), (0, threshold / 2.0), 0.5
    )
    ready_to_open = hamacher_product(above_floor, in_place)
    door_angle = -theta
    opened = 0.2 * (theta < -np.pi / 90.0) + 0.8 * tolerance(
        np.pi / 2.0 + np.pi / 6 - door_angle, (0, 0.5), np.pi / 3.0
    )
    reward = (0 + 2.0 * hamacher_product(ready_to_open, reward_grab)) + 8.0 * opened
    success = np.abs(obs[:, 4] - ep["_target_pos"][:, 0]) <= 0.08
    return np.where(success, 10.0, reward), success


def _door_close(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    target_radius = 0.05
    obj, target = obs[:, 4:7], ep["_target_pos"]
    tcp_to_target = norm(frame.tcp_center - target)
    obj_to_target = norm(obj - target)
    in_place = tolerance(obj_to_target, (0, target_radius), ep["in_place_margin"], "gaussian")
    hand_margin = norm(ep["hand_init_pos"] - obj) + 0.1
    hand_in_place = tolerance(tcp_to_target, (0, 0.25 * target_radius), hand_margin, "gaussian")
    reward = 3 * hand_in_place + 6 * in_place
    return np.where(obj_to_target < target_radius, 10.0, reward), obj_to_target <= 0.08


def _in_place_margin(env: Any) -> dict[str, float]:
    return {"in_place_margin": float(np.linalg.norm(env.obj_init_pos - env._target_pos))}


# drawer-close-v3 (SawyerDrawerCloseEnvV3) and drawer-open-v3 (SawyerDrawerOpenEnvV3)


def _drawer_close_object(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    return frame.body("drawer_link") + np.array([0.0, -0.16, 0.05]), np.zeros((len(frame.qpos), 4))


def _drawer_open_object(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    position = frame.body("drawer_link") + np.array([0.0, -0.16, 0.0])
    return position, frame.body_quaternion("drawer_link")


def _drawer_close(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    target_radius = 0.05  # SawyerXYZEnv.TARGET_RADIUS; the class's own _TARGET_RADIUS is unused
    obj = obs[:, 4:7]
    target_to_obj = norm(obj - ep["_target_pos"])
    margin = np.abs(ep["target_to_obj_init"] - target_radius)
    in_place = tolerance(target_to_obj, (0, target_radius), margin)
    handle_reach_radius = 0.005
    tcp_to_obj = norm(obj - frame.tcp_center)
    reach_margin = np.abs(ep["tcp_to_obj_init"] - handle_reach_radius)
    reach = tolerance(tcp_to_obj, (0, handle_reach_radius), reach_margin, "gaussian")
    effort = actions[:, 3]
    gripper_closed = np.minimum(np.maximum(0, effort), 1)
    # A positive float32 effort makes the rest float32 there (`mixed`).
    narrow = (effort > 0) & (effort.dtype == np.float32)
    reach = mixed(narrow, hamacher_product, reach, gripper_closed)
    reward = mixed(narrow, hamacher_product, reach, in_place)
    closed = target_to_obj <= target_radius + 0.015
    reward = np.where(closed, 1.0, reward)
    reward = mixed(narrow & ~closed, lambda r: r * 10, reward)
    return reward, closed


def _drawer_close_margins(env: Any) -> dict[str, float]:
    return {
        "target_to_obj_init": float(np.linalg.norm(env.obj_init_pos - env._target_pos)),
        "tcp_to_obj_init": float(np.linalg.norm(env.obj_init_pos - env.init_tcp)),
    }


def _drawer_open(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    gripper, handle = obs[:, :3], obs[:, 4:7]
    handle_error = norm(handle - ep["_target_pos"])
    reward_for_opening = tolerance(handle_error, (0, 0.02), ep["maxDist"])
    gripper_error = (handle - gripper) * np.array([3.0, 3.0, 1.0])
    reward_for_caging = tolerance(norm(gripper_error), (0, 0.01), ep["gripper_error_init"])
    reward = (reward_for_caging + reward_for_opening) * 5.0
    return reward, handle_error <= 0.03


def _drawer_open_margins(env: Any) -> dict[str, float]:
    handle_pos_init = env._target_pos + np.array([0.0, env.maxDist, 0.0])
    gripper_error_init = (handle_pos_init - env.init_tcp) * np.array([3.0, 3.0, 1.0])
    return {"gripper_error_init": float(np.linalg.norm(gripper_error_init))}


# button-press-topdown-v3 (SawyerButtonPressTopdownEnvV3)


def _button_object(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    position = frame.body("button") + np.array([0.0, 0.0, 0.193])
    return position, frame.body_quaternion("button")


def _button_press_topdown(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    obj = obs[:, 4:7]
    tcp_to_obj = norm(obj - frame.tcp_center)
    tcp_to_obj_init = norm(obj - ep["init_tcp"])
    obj_to_target = np.abs(ep["_target_pos"][:, 2] - obj[:, 2])
    tcp_closed = 1 - obs[:, 3]
    near_button = tolerance(tcp_to_obj, (0, 0.01), tcp_to_obj_init)
    button_pressed = tolerance(obj_to_target, (0, 0.005), ep["_obj_to_target_init"])
    reward = 5 * hamacher_product(tcp_closed, near_button)
    reward = np.where(tcp_to_obj <= 0.03, reward + 5 * button_pressed, reward)
    return reward, obj_to_target <= 0.024


# window-open-v3 (SawyerWindowOpenEnvV3)


def _window_handle(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    return frame.site("handleOpenStart"), np.zeros((len(frame.qpos), 4))


def _window_open(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    target_radius = 0.05
    obj = frame.site("handleOpenStart")
    dx = obj[:, 0] - ep["_target_pos"][:, 0]
    target_to_obj = np.sqrt(dx * dx)  # np.linalg.norm of one number
    margin = np.abs(ep["target_to_obj_init"] - target_radius)
    in_place = tolerance(target_to_obj, (0, target_radius), margin)
    handle_radius = 0.02
    tcp_to_obj = norm(obj - frame.tcp_center)
    reach = tolerance(tcp_to_obj, (0, handle_radius), np.abs(ep["tcp_to_obj_init"] - handle_radius))
    return 10 * hamacher_product(reach, in_place), target_to_obj <= target_radius


def _window_open_margins(env: Any) -> dict[str, float]:
    return {
        "target_to_obj_init": float(np.linalg.norm(env.obj_init_pos[0] - env._target_pos[0])),
        "tcp_to_obj_init": float(np.linalg.norm(env.window_handle_pos_init - env.init_tcp)),
    }


# peg-insert-side-v3 (SawyerPegInsertionSideEnvV3)

PEG_SCALE = np.array([1.0, 2.0, 2.0])


def _peg_object(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    return frame.site("pegGrasp"), frame.site_quaternion("pegGrasp")


def rect_prism_tolerance(curr: np.ndarray, zero: np.ndarray, one: np.ndarray) -> np.ndarray:
    """reward_utils.rect_prism_tolerance: the product of curr's scaled coordinates inside the
    box from `zero` to `one`, 1 outside it."""
    ascending = one >= zero
    inside = np.where(
        ascending, (zero <= curr) & (curr <= one), (one <= curr) & (curr <= zero)
    ).all(axis=1)
    scale = (curr - zero) / (one - zero)
    value: np.ndarray = np.where(inside, scale[:, 0] * scale[:, 1] * scale[:, 2], 1.0)
    return value


def _peg_insert_side(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    obj, tcp_opened = obs[:, 4:7], obs[:, 3]
    obj_head = frame.site("pegHead")
    tcp_to_obj = norm(obj - frame.tcp_center)
    obj_to_target = norm((obj_head - ep["_target_pos"]) * PEG_SCALE)
    in_place = tolerance(obj_to_target, (0, 0.07), ep["in_place_margin"])
    box_1 = rect_prism_tolerance(
        obj_head,
        zero=frame.site("bottom_right_corner_collision_box_1"),
        one=frame.site("top_left_corner_collision_box_1"),
    )
    box_2 = rect_prism_tolerance(
        obj_head,
        zero=frame.site("bottom_right_corner_collision_box_2"),
        one=frame.site("top_left_corner_collision_box_2"),
    )
    in_place = hamacher_product(in_place, hamacher_product(box_2, box_1))
    object_grasped, narrow = _caging_reward(
        frame, actions, obj, ep, obj_radius=0.0075, pad_success_thresh=0.03, xz_thresh=0.005,
        high_density=True,
    )  # fmt: skip
    grasped = (tcp_to_obj < 0.08) & (tcp_opened > 0) & (obj[:, 2] - 0.01 > ep["obj_init_pos"][:, 2])
    object_grasped = np.where(grasped, 1.0, object_grasped)
    narrow = narrow & ~grasped
    reward = mixed(narrow, hamacher_product, object_grasped, in_place)
    reward = np.where(grasped, reward + (1.0 + 5 * in_place), reward)
    success = obj_to_target <= 0.07
    return np.where(success, 10.0, reward), success


def _peg_margins(env: Any) -> dict[str, float]:
    margin = np.linalg.norm((env.peg_head_pos_init - env._target_pos) * PEG_SCALE)
    return {"in_place_margin": float(margin), **_caging_xz_margin(0.005)(env)}


# sweep-v3 (SawyerSweepEnvV3) and sweep-into-v3 (SawyerSweepIntoGoalEnvV3), with their own
# caging reward


def _body_object(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    """The body "obj" and its quaternion (sweep)."""
    return frame.body("obj"), frame.body_quaternion("obj")


def _sweep_caging(
    frame: Frame, obj: np.ndarray, ep: Episode, *, grip_success_margin: float
) -> np.ndarray:
    """The sweeps' _gripper_caging_reward (obj_radius 0.02): it grips with the pads' y
    distance, not the effort, so it stays in float64."""
    obj_radius, pad_success_margin = 0.02, 0.05
    tcp = frame.tcp_center
    delta_object_y_left_pad = frame.body("leftpad")[:, 1] - obj[:, 1]
    delta_object_y_right_pad = obj[:, 1] - frame.body("rightpad")[:, 1]
    # init_left_pad and init_right_pad are views of MjData (see _pick_place_caging).
    right_margin = np.abs(np.abs(obj[:, 1] - frame.body("rightpad")[:, 1]) - pad_success_margin)
    left_margin = np.abs(np.abs(obj[:, 1] - frame.body("leftpad")[:, 1]) - pad_success_margin)
    caging_bounds = (obj_radius, pad_success_margin)
    gripping_bounds = (obj_radius, grip_success_margin)
    right_caging = tolerance(delta_object_y_right_pad, caging_bounds, right_margin)
    left_caging = tolerance(delta_object_y_left_pad, caging_bounds, left_margin)
    right_gripping = tolerance(delta_object_y_right_pad, gripping_bounds, right_margin)
    left_gripping = tolerance(delta_object_y_left_pad, gripping_bounds, left_margin)
    y_caging = hamacher_product(right_caging, left_caging)
    y_gripping = hamacher_product(right_gripping, left_gripping)
    tcp_obj_norm_x_z = _xz_distance(tcp, obj)
    x_z_caging = tolerance(
        tcp_obj_norm_x_z, (0, ep["x_z_success_margin"][0]), ep["tcp_obj_x_z_margin"]
    )
    caging = hamacher_product(y_caging, x_z_caging)
    gripping = np.where(caging > 0.95, y_gripping, 0.0)
    return (caging + gripping) / 2


def _sweep_reward(
    frame: Frame, obs: np.ndarray, ep: Episode, target: np.ndarray, in_place_margin: np.ndarray,
    grip_success_margin: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    target_radius = 0.05
    obj = obs[:, 4:7]
    obj_to_target = norm(obj - target)
    in_place = tolerance(obj_to_target, (0, target_radius), in_place_margin)
    object_grasped = _sweep_caging(frame, obj, ep, grip_success_margin=grip_success_margin)
    in_place_and_object_grasped = hamacher_product(object_grasped, in_place)
    reward = (2 * object_grasped) + (6 * in_place_and_object_grasped)
    return np.where(obj_to_target < target_radius, 10.0, reward), obj_to_target <= 0.05


def _sweep(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    target = ep["_target_pos"]
    return _sweep_reward(frame, obs, ep, target, ep["in_place_margin"], 0.02 + 0.01)


def _sweep_into(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    obj = obs[:, 4:7]
    target = np.stack((ep["_target_pos"][:, 0], ep["_target_pos"][:, 1], obj[:, 2]), axis=1)
    in_place_margin = norm(ep["obj_init_pos"] - target)
    return _sweep_reward(frame, obs, ep, target, in_place_margin, 0.02 + 0.005)


def _sweep_margins(x_z_success_margin: float) -> Callable[[Any], dict[str, float]]:
    def margins(env: Any) -> dict[str, float]:
        init_obj_x_z = env.obj_init_pos + np.array([0.0, -env.obj_init_pos[1], 0.0])
        init_tcp_x_z = env.init_tcp + np.array([0.0, -env.init_tcp[1], 0.0])
        margin = np.linalg.norm(init_obj_x_z - init_tcp_x_z, ord=2) - x_z_success_margin
        return {
            "in_place_margin": float(np.linalg.norm(env.obj_init_pos - env._target_pos)),
            "tcp_obj_x_z_margin": float(margin),
            "x_z_success_margin": x_z_success_margin,
        }

    return margins


# basketball-v3 (SawyerBasketballEnvV3)

BASKETBALL_SCALE = np.array([1.0, 1.0, 2.0])


def _basketball_object(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    return frame.body("bsktball"), frame.body_quaternion("bsktball")


def _basketball(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    target_radius = 0.08
    obj, tcp_opened = obs[:, 4:7], obs[:, 3]
    # Meta-World's _target_pos is a view of the goal site's position (data.site("goal").xpos).
    target = frame.site("goal").copy()
    target[:, 2] = 0.3
    target_to_obj = norm((obj - target) * BASKETBALL_SCALE)
    target_to_obj_init = norm((ep["obj_init_pos"] - target) * BASKETBALL_SCALE)
    in_place = tolerance(target_to_obj, (0, target_radius), target_to_obj_init)
    tcp_to_obj = norm(obj - frame.tcp_center)
    object_grasped, narrow = _caging_reward(
        frame, actions, obj, ep, obj_radius=0.025, pad_success_thresh=0.06, xz_thresh=0.005,
        high_density=True,
    )  # fmt: skip
    grasped = (
        (tcp_to_obj < 0.035) & (tcp_opened > 0) & (obj[:, 2] - 0.01 > ep["obj_init_pos"][:, 2])
    )
    object_grasped = np.where(grasped, 1.0, object_grasped)
    reward = mixed(narrow & ~grasped, hamacher_product, object_grasped, in_place)
    reward = np.where(grasped, reward + (1.0 + 5.0 * in_place), reward)
    success = target_to_obj < target_radius
    return np.where(success, 10.0, reward), target_to_obj <= target_radius


# shelf-place-v3 (SawyerShelfPlaceEnvV3)


def _shelf_place(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    target_radius = 0.05
    obj, tcp_opened, target = obs[:, 4:7], obs[:, 3], ep["_target_pos"]
    obj_to_target = norm(obj - target)
    tcp_to_obj = norm(obj - frame.tcp_center)
    in_place = tolerance(obj_to_target, (0, target_radius), ep["in_place_margin"])
    object_grasped, narrow = _caging_reward(
        frame, actions, obj, ep, obj_radius=0.02, pad_success_thresh=0.05, xz_thresh=0.01
    )
    reward = mixed(narrow, hamacher_product, object_grasped, in_place)
    x, y, z = obj[:, 0], obj[:, 1], obj[:, 2]
    near_shelf = (z > 0.0) & (z < 0.24) & (target[:, 0] - 0.15 < x) & (x < target[:, 0] + 0.15)
    below = near_shelf & ((target[:, 1] - 3 * target_radius) < y) & (y < target[:, 1])
    z_scaling = (0.24 - z) / 0.24
    y_scaling = (y - (target[:, 1] - 3 * target_radius)) / (3 * target_radius)
    bound_loss = hamacher_product(y_scaling, z_scaling)
    in_place = np.where(below, np.clip(in_place - bound_loss, 0.0, 1.0), in_place)
    in_place = np.where(near_shelf & (y > target[:, 1]), 0.0, in_place)
    lifted = (tcp_to_obj < 0.025) & (tcp_opened > 0) & (z - 0.01 > ep["obj_init_pos"][:, 2])
    reward = np.where(lifted, mixed(narrow, np.add, reward, 1.0 + 5.0 * in_place), reward)
    return np.where(obj_to_target < target_radius, 10.0, reward), obj_to_target <= 0.07


def _shelf_margins(env: Any) -> dict[str, float]:
    return {**_in_place_margin(env), **_caging_xz_margin(0.01)(env)}


# lever-pull-v3 (SawyerLeverPullEnvV3)

LEVER_SCALE = np.array([4.0, 1.0, 4.0])
LEVER_OFFSET = np.array([0.0, 0.055, 0.07])


def _lever_object(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    return frame.site("leverStart"), frame.geom_quaternion("objGeom")


def _lever_pull(
    frame: Frame, obs: np.ndarray, actions: np.ndarray, ep: Episode
) -> tuple[np.ndarray, np.ndarray]:
    gripper, lever = obs[:, :3], obs[:, 4:7]
    shoulder_to_lever = (gripper + LEVER_OFFSET - lever) * LEVER_SCALE
    ready_to_lift = tolerance(norm(shoulder_to_lever), (0, 0.02), ep["shoulder_to_lever_init"])
    lever_angle = -frame.joint("LeverAxis")
    lever_error = np.abs(lever_angle - np.pi / 2.0)
    obj_to_target = norm(lever - ep["_target_pos"])
    in_place = tolerance(obj_to_target, (0, 0.04), ep["in_place_margin"])
    return 10.0 * hamacher_product(ready_to_lift, in_place), lever_error <= np.pi / 24


def _lever_margins(env: Any) -> dict[str, float]:
    init = (env.init_tcp + LEVER_OFFSET - env._lever_pos_init) * LEVER_SCALE
    return {
        "shoulder_to_lever_init": float(np.linalg.norm(init)),
        "in_place_margin": float(np.linalg.norm(env._lever_pos_init - env._target_pos)),
    }


OBJECT = Reads(bodies=("obj",), geoms=("objGeom",))

DOOR = Reads(geoms=("handle",), joints=("doorjoint",))
GOAL_AND_OBJECT = ("_target_pos", "obj_init_pos")
SWEPT = Reads(bodies=("obj",), body_quaternions=True)
PEG_SITES = (
    "pegGrasp",
    "pegHead",
    "bottom_right_corner_collision_box_1",
    "top_left_corner_collision_box_1",
    "bottom_right_corner_collision_box_2",
    "top_left_corner_collision_box_2",
)

CLASSES: dict[str, ClassDefinition] = {
    "reach-v3": ClassDefinition(
        OBJECT, _object_geom, _reach, ("_target_pos",), _reach_margins, single_reset=True
    ),
    "push-v3": ClassDefinition(
        OBJECT, _object_geom, _push, GOAL_AND_OBJECT, _push_margins, single_reset=True
    ),
    "pick-place-v3": ClassDefinition(
        OBJECT,
        _object_geom,
        _pick_place,
        GOAL_AND_OBJECT,
        _pick_place_margins,
        single_reset=True,
    ),
    "door-open-v3": ClassDefinition(DOOR, _door_handle, _door_open, ("_target_pos",)),
    "door-close-v3": ClassDefinition(
        Reads(geoms=("handle",)),
        _door_handle,
        _door_close,
        ("_target_pos", "hand_init_pos"),
        _in_place_margin,
    ),
    "drawer-close-v3": ClassDefinition(
        Reads(bodies=("drawer_link",)),
        _drawer_close_object,
        _drawer_close,
        ("_target_pos",),
        _drawer_close_margins,
    ),
    "drawer-open-v3": ClassDefinition(
        Reads(bodies=("drawer_link",), body_quaternions=True),
        _drawer_open_object,
        _drawer_open,
        ("_target_pos", "maxDist"),
        _drawer_open_margins,
    ),
    "button-press-topdown-v3": ClassDefinition(
        Reads(bodies=("button",), body_quaternions=True),
        _button_object,
        _button_press_topdown,
        ("_target_pos", "init_tcp", "_obj_to_target_init"),
    ),
    "window-open-v3": ClassDefinition(
        Reads(sites=("handleOpenStart",)),
        _window_handle,
        _window_open,
        ("_target_pos",),
        _window_open_margins,
    ),
    "peg-insert-side-v3": ClassDefinition(
        Reads(sites=PEG_SITES, site_matrices=True),
        _peg_object,
        _peg_insert_side,
        GOAL_AND_OBJECT,
        _peg_margins,
    ),
    "sweep-v3": ClassDefinition(
        SWEPT, _body_object, _sweep, GOAL_AND_OBJECT, _sweep_margins(0.005), single_reset=True
    ),
    "sweep-into-v3": ClassDefinition(
        OBJECT, _object_geom, _sweep_into, GOAL_AND_OBJECT, _sweep_margins(0.01), single_reset=True
    ),
    "basketball-v3": ClassDefinition(
        Reads(bodies=("bsktball",), sites=("goal",), body_quaternions=True),
        _basketball_object,
        _basketball,
        ("obj_init_pos",),
        _caging_xz_margin(0.005),
    ),
    "shelf-place-v3": ClassDefinition(
        OBJECT, _object_geom, _shelf_place, GOAL_AND_OBJECT, _shelf_margins
    ),
    "lever-pull-v3": ClassDefinition(
        Reads(sites=("leverStart",), geoms=("objGeom",), joints=("LeverAxis",)),
        _lever_object,
        _lever_pull,
        ("_target_pos",),
        _lever_margins,
    ),
}
