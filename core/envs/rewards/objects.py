"""The classes whose task is an object the gripper moves: reach, push, pick-place,
peg-insert-side, sweep, sweep-into, basketball, shelf-place."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from core.envs.rewards.definition import ClassDefinition, Episode, Reads
from core.envs.rewards.shaping import (
    caging_reward,
    caging_xz_margin,
    gripping_in_float32,
    hamacher_product,
    in_place_margin,
    mixed,
    tolerance,
    xz_distance,
)
from core.envs.rewards.vectors import norm

if TYPE_CHECKING:
    from core.envs.rewards.frame import Frame


def _object_geom(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    """The body "obj" and the rotation of its geom "objGeom" (reach, push, pick-place, ...)."""
    return frame.body("obj"), frame.geom_quaternion("objGeom")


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
    object_grasped, narrow = caging_reward(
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
        **caging_xz_margin(0.005)(env),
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
    tcp_obj_norm_x_z = xz_distance(tcp, obj)
    x_z_caging = tolerance(tcp_obj_norm_x_z, (0, x_z_success_margin), ep["tcp_obj_x_z_margin"])
    effort = actions[:, 3]
    gripper_closed = np.minimum(np.maximum(0, effort), 1)
    caging = hamacher_product(y_caging, x_z_caging)
    narrow = gripping_in_float32(caging, effort)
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
    object_grasped, narrow = caging_reward(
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
    return {"in_place_margin": float(margin), **caging_xz_margin(0.005)(env)}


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
    tcp_obj_norm_x_z = xz_distance(tcp, obj)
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
    object_grasped, narrow = caging_reward(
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
    object_grasped, narrow = caging_reward(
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
    return {**in_place_margin(env), **caging_xz_margin(0.01)(env)}


OBJECT = Reads(bodies=("obj",), geoms=("objGeom",))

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
        caging_xz_margin(0.005),
    ),
    "shelf-place-v3": ClassDefinition(
        OBJECT, _object_geom, _shelf_place, GOAL_AND_OBJECT, _shelf_margins
    ),
}
