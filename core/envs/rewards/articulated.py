"""The classes whose task is a joint of the scene the gripper moves: doors, drawers, the
button, the window, the lever."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from core.envs.rewards.definition import ClassDefinition, Episode, Reads
from core.envs.rewards.shaping import (
    hamacher_product,
    in_place_margin,
    mixed,
    tolerance,
)
from core.envs.rewards.vectors import norm

if TYPE_CHECKING:
    from core.envs.rewards.frame import Frame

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


DOOR = Reads(geoms=("handle",), joints=("doorjoint",))


CLASSES: dict[str, ClassDefinition] = {
    "door-open-v3": ClassDefinition(DOOR, _door_handle, _door_open, ("_target_pos",)),
    "door-close-v3": ClassDefinition(
        Reads(geoms=("handle",)),
        _door_handle,
        _door_close,
        ("_target_pos", "hand_init_pos"),
        in_place_margin,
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
    "lever-pull-v3": ClassDefinition(
        Reads(sites=("leverStart",), geoms=("objGeom",), joints=("LeverAxis",)),
        _lever_object,
        _lever_pull,
        ("_target_pos",),
        _lever_margins,
    ),
}
