"""The fast env path (`env_backend: fast`): Meta-World's own environments, minus its hot spots.

Meta-World stays what defines a task: its model, its physics, its `step`, its rewards and
success checks all run unchanged. What changes is three per-step helpers, replaced on the
env instance by code that computes the same numbers without Python-level overhead:

- the 18-number observation of hand, gripper and object (`_get_curr_obs_combined_no_goal`):
  body and geom ids resolved once instead of looked up by name every step, no
  `np.split` / `np.hstack` chains, and the object's quaternion from MuJoCo's `mju_mat2Quat`
  instead of building a SciPy `Rotation` (which also re-orthogonalises the matrix);
- the gripper-object contact test (`touching_object`, in push and pick-place rewards):
  one vectorised pass over MuJoCo's contact arrays instead of Python loops over contacts.

Equality (tests/test_fast_env.py replays recorded episodes through both): rewards and
success flags are identical; observations agree to 1e-12, and differ only in the object
quaternion, where SciPy and MuJoCo round differently (~1e-16). The quaternion is returned in
SciPy's order (x, y, z, w) and with SciPy's sign: the component SciPy's algorithm divides by
(the largest of the three diagonal entries and the trace) is positive.
"""

from __future__ import annotations

import types
from typing import Any

import mujoco
import numpy as np

# ML1 tasks whose observation is hand, gripper, one object (position, quaternion), goal.
FAST_TASKS = frozenset({"reach-v3", "push-v3", "pick-place-v3"})


def object_quaternion(xmat: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (row-major, 9 numbers), signed as SciPy signs it."""
    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, xmat)
    quat = wxyz[[1, 2, 3, 0]]
    m = xmat.reshape(3, 3)
    decision = (m[0, 0], m[1, 1], m[2, 2], m[0, 0] + m[1, 1] + m[2, 2])
    pivot = int(np.argmax(decision))  # SciPy's branch: this component comes out positive
    return -quat if quat[pivot] < 0 else quat


def accelerate(env: Any) -> Any:
    """Replace the hot helpers on this Meta-World env instance; returns the same env."""
    model, data = env.model, env.data
    hand = model.body("hand").id
    right_claw, left_claw = model.body("rightclaw").id, model.body("leftclaw").id
    obj = model.body("obj").id
    obj_geom = model.geom("objGeom").id
    pads = model.geom("leftpad_geom").id, model.geom("rightpad_geom").id
    padding = env._obs_obj_max_len - 7  # zeros after the one object's position and quaternion

    def hand_gripper_object(self: Any) -> np.ndarray:
        gripper = np.linalg.norm(data.xpos[right_claw] - data.xpos[left_claw])
        return np.concatenate(
            (
                data.xpos[hand],
                (np.clip(gripper / 0.1, 0.0, 1.0),),
                data.xpos[obj],
                object_quaternion(data.geom_xmat[obj_geom]),
                np.zeros(padding),
            )
        )

    def touching_object(self: Any, object_geom_id: int) -> bool:
        contacts = data.contact
        geom1, geom2 = contacts.geom1, contacts.geom2
        with_object = (geom1 == object_geom_id) | (geom2 == object_geom_id)
        force = data.efc_force[contacts.efc_address]
        left, right = ((with_object & ((geom1 == pad) | (geom2 == pad))) for pad in pads)
        return bool(force[left].sum() > 0 and force[right].sum() > 0)

    env._get_curr_obs_combined_no_goal = types.MethodType(hand_gripper_object, env)
    env.touching_object = types.MethodType(touching_object, env)
    return env
