"""The fast env path (`env_backend: fast`): Meta-World's own environments, minus its hot spots.

Meta-World stays what defines a task: its model, its physics, its `step`, its rewards and
success checks all run unchanged, for every one of the 50 v3 tasks. What changes is a few
per-step helpers, overridden in a subclass of the task's class that computes the same
numbers without Python-level overhead:

- the 18-number observation of hand, gripper and objects (`_get_curr_obs_combined_no_goal`):
  ids resolved once instead of looked up by name every step, and the objects' positions and
  quaternions interleaved in one `np.concatenate` instead of `np.split` / `np.hstack` chains. The
  positions and quaternions are still the task's own `_get_pos_objects` and
  `_get_quat_objects`, except where Meta-World builds a SciPy `Rotation` from a frame's
  matrix (22 tasks, `SCIPY_FRAMES`): there MuJoCo's `mju_mat2Quat` gives the quaternion;
- the gripper-object contact test (`touching_object`, in the rewards of the grasping tasks):
  one vectorised pass over MuJoCo's contact arrays instead of Python loops over contacts;
- the name lookups the rewards and `step` make every step (`tcp_center`, `get_body_com`,
  `_get_site_pos`, `_set_pos_site`): ids resolved once.

Equality (tests/core/test_fast_env.py replays random and scripted-expert episodes through both, on
every task): rewards, success flags and info are identical; observations agree to 1e-12 and
differ only in a quaternion built by SciPy, where SciPy and MuJoCo round differently
(~1e-16). That quaternion is returned in SciPy's order (x, y, z, w) and with SciPy's sign:
the component SciPy's algorithm divides by (the largest of the three diagonal entries and
the trace) is positive.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from metaworld.sawyer_xyz_env import SawyerXYZEnv

# Tasks whose `_get_quat_objects` converts a frame's rotation matrix with SciPy:
# (the kind of frame, its name, zeros Meta-World appends for a second object without one).
SCIPY_FRAMES: dict[str, tuple[str, str, int]] = {
    **dict.fromkeys(("coffee-pull-v3", "coffee-push-v3"), ("geom", "mug", 0)),
    **dict.fromkeys(("door-close-v3", "door-open-v3"), ("geom", "handle", 0)),
    **dict.fromkeys(
        (
            "lever-pull-v3",
            "pick-place-v3",
            "pick-place-wall-v3",
            "push-back-v3",
            "push-v3",
            "push-wall-v3",
            "reach-v3",
            "reach-wall-v3",
            "shelf-place-v3",
            "sweep-into-v3",
        ),
        ("geom", "objGeom", 0),
    ),
    **dict.fromkeys(
        (
            "plate-slide-v3",
            "plate-slide-back-v3",
            "plate-slide-side-v3",
            "plate-slide-back-side-v3",
        ),
        ("geom", "puck", 0),
    ),
    "peg-insert-side-v3": ("site", "pegGrasp", 0),
    "soccer-v3": ("body", "soccer_ball", 0),
    **dict.fromkeys(("stick-pull-v3", "stick-push-v3"), ("body", "stick", 4)),
}


def object_quaternion(xmat: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (row-major, 9 numbers), signed as SciPy signs it."""
    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, xmat)
    quat = wxyz[[1, 2, 3, 0]]
    m = xmat.reshape(3, 3)
    decision = (m[0, 0], m[1, 1], m[2, 2], m[0, 0] + m[1, 1] + m[2, 2])
    pivot = int(np.argmax(decision))  # SciPy's branch: this component comes out positive
    return -quat if quat[pivot] < 0 else quat


class _Ids:
    """Name-to-id tables of one env's model, filled on first use of each name."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.known: dict[tuple[str, str], int] = {}
        # The Sawyer's own, used every step.
        self.hand = self.body("hand")
        self.right_claw, self.left_claw = self.body("rightclaw"), self.body("leftclaw")
        self.right_finger = self.site("rightEndEffector")
        self.left_finger = self.site("leftEndEffector")
        self.pads = self.geom("leftpad_geom"), self.geom("rightpad_geom")

    def _id(self, kind: str, name: str) -> int:
        if (kind, name) not in self.known:
            self.known[kind, name] = getattr(self.model, kind)(name).id
        return self.known[kind, name]

    def body(self, name: str) -> int:
        return self._id("body", name)

    def site(self, name: str) -> int:
        return self._id("site", name)

    def geom(self, name: str) -> int:
        return self._id("geom", name)


class _FastHelpers(SawyerXYZEnv):
    """The overridden helpers; mixed in before a task's own class by `fast_class`."""

    _ids: _Ids
    _scipy_frame: tuple[str, int, int] | None  # (MjData's matrix array, id, trailing zeros)

    @property
    def tcp_center(self) -> np.ndarray:
        xpos: np.ndarray = self.data.site_xpos
        center: np.ndarray = (xpos[self._ids.right_finger] + xpos[self._ids.left_finger]) / 2.0
        return center

    def get_body_com(self, body_name: str) -> np.ndarray:
        position: np.ndarray = self.data.xpos[self._ids.body(body_name)]
        return position

    def _get_site_pos(self, site_name: str) -> np.ndarray:
        position: np.ndarray = self.data.site_xpos[self._ids.site(site_name)].copy()
        return position

    def _set_pos_site(self, name: str, pos: np.ndarray) -> None:
        self.data.site_xpos[self._ids.site(name)] = pos[:3]

    def _get_quat_objects(self) -> np.ndarray:
        if self._scipy_frame is None:
            return super()._get_quat_objects()
        matrices, frame, zeros = self._scipy_frame
        quat = object_quaternion(getattr(self.data, matrices)[frame])
        return np.concatenate((quat, np.zeros(zeros))) if zeros else quat

    def _get_curr_obs_combined_no_goal(self) -> np.ndarray:
        xpos, ids = self.data.xpos, self._ids
        gripper = np.linalg.norm(xpos[ids.right_claw] - xpos[ids.left_claw])
        position, quaternion = self._get_pos_objects(), self._get_quat_objects()
        n_objects = len(position) // 3
        parts = [xpos[ids.hand], (min(max(gripper / 0.1, 0.0), 1.0),)]
        for i in range(n_objects):  # each object's position, then its quaternion
            parts += (position[3 * i : 3 * i + 3], quaternion[4 * i : 4 * i + 4])
        parts.append(np.zeros(self._obs_obj_max_len - 7 * n_objects))
        return np.concatenate(parts)

    def touching_object(self, object_geom_id: int) -> bool:
        data = self.data
        contacts = data.contact
        geom1, geom2 = contacts.geom1, contacts.geom2
        with_object = (geom1 == object_geom_id) | (geom2 == object_geom_id)
        force = data.efc_force[contacts.efc_address]
        left, right = ((with_object & ((geom1 == pad) | (geom2 == pad))) for pad in self._ids.pads)
        return bool(force[left].sum() > 0 and force[right].sum() > 0)


_FAST_CLASSES: dict[type, type] = {}


def fast_class(task_class: type) -> type:
    """The accelerated subclass of one Meta-World task class (made once per class)."""
    if task_class not in _FAST_CLASSES:
        name = f"Fast{task_class.__name__}"
        _FAST_CLASSES[task_class] = type(name, (_FastHelpers, task_class), {})
    return _FAST_CLASSES[task_class]


def accelerate(env: Any, env_class: str) -> Any:
    """Turn this Meta-World env of `env_class` into its accelerated subclass; the same env."""
    env.__class__ = fast_class(type(env))
    env._ids = _Ids(env.model)
    env._scipy_frame = None
    if env_class in SCIPY_FRAMES:
        kind, name, zeros = SCIPY_FRAMES[env_class]
        matrices = {"geom": "geom_xmat", "site": "site_xmat", "body": "xmat"}[kind]
        env._scipy_frame = (matrices, getattr(env._ids, kind)(name), zeros)
    return env
