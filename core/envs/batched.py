"""The batched env path (`env_backend: batched`): the K episodes of a group stepped as one.

Meta-World steps one env at a time, and most of a step is not physics: the mocap target,
the observation, the reward and the success check are a few small array operations, each
paid for once per env in Python. Here K envs of one class are one object. Actions (K, 4) go
in; observations (K, 39), rewards (K,) and success flags (K,) come out:

1. the mocap target of every env, `clip(mocap + clip(a[:3], -1, 1) * action_scale)`, as one
   array operation over K (Meta-World's `set_xyz_action`);
2. MuJoCo's physics, per env: `mj_step(nstep=frame_skip)` with the gripper's control
   `(a[3], -a[3])`, then `mj_forward`, as Meta-World's `step` calls them;
3. the positions and rotation matrices the task reads, gathered from each env into (K, ...)
   arrays (`Frame`);
4. the observation, its clip to the observation space, the reward and the success check as
   array operations over K, written for each covered class from Meta-World's own definition
   (core/envs/rewards.py).

Resets stay Meta-World's own `set_task` and `reset_model` on each env: they run once an
episode, and they draw the episode's goal and object positions, so they remain the
definition of a task (`_reset_one` says which of Meta-World's two `reset_model` calls a
class may skip). What the reward needs from a reset (the initial object and gripper
positions and the margins built from them) is read once an episode, computed with
Meta-World's own scalar code.

What the step leaves out of Meta-World's, and why it changes no returned number:

- `mj_rnePostConstraint` (gymnasium's) computes body accelerations and forces nobody reads.
- The goal sites Meta-World moves after the physics (`_target_site_config`) are moved back
  by its own `mj_forward` to where the model puts them.
- Meta-World's contact test, which enters only its `grasp_success` info entry: only
  `success` comes out, the one entry this project reads.

`mj_forward` stays: `mj_kinematics` alone would give every position the step returns, but
`mj_forward` also saves the constraint solver's warm start for the next step, and without
it the state departs by 1e-16 at the next step and by 1e-10 within 20 (measured on reach).

Equality is proven by replay (tests/core/test_batched_env.py): full 500-step episodes of random
and scripted-expert actions through Meta-World's env and this path, with resets and goal
changes. Observations and rewards agree within 1e-12 and success flags are identical on every
step. They need not be identical: Meta-World's norms go through BLAS, and a norm over the
last axis of a (K, 3) array may round the last bit differently.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from core.envs.rewards import CLASSES, ClassDefinition, Episode, Frame, norm

# The Sawyer's own bodies and sites, which every observation and reward reads.
SAWYER_BODIES = ("hand", "rightclaw", "leftclaw", "leftpad", "rightpad")
SAWYER_SITES = ("rightEndEffector", "leftEndEffector")
# Meta-World pads the objects' positions and quaternions to 14 numbers; a covered class has
# one object, 7 of them.
OBS_OBJECT_LEN = 14


def covered(env_class: str) -> bool:
    """Whether the batched path defines this Meta-World env class."""
    return env_class in CLASSES


class BatchedEnvs:
    """K Meta-World envs of one covered class, reset by Meta-World and stepped as one."""

    def __init__(self, envs: list[Any], env_class: str) -> None:
        if not covered(env_class):
            raise ValueError(f"the batched env path does not cover {env_class}")
        self.envs = envs
        self.k = len(envs)
        self.definition: ClassDefinition = CLASSES[env_class]
        first = envs[0]
        if first.reward_function_version != "v2" or first.model.nmocap != 1:
            raise ValueError(f"{env_class}: only v2 rewards and one mocap body are covered")
        self.frame_skip = int(first.frame_skip)
        self.action_scale = first.action_scale
        self.mocap_low, self.mocap_high = first.mocap_low, first.mocap_high
        self.max_path_length = int(first.max_path_length)
        reads = self.definition.reads
        bodies = SAWYER_BODIES + tuple(b for b in reads.bodies if b not in SAWYER_BODIES)
        sites = SAWYER_SITES + tuple(s for s in reads.sites if s not in SAWYER_SITES)
        self.frame = Frame(bodies, sites, reads.geoms, self.k)
        model = first.model
        self._body_ids = np.array([model.body(n).id for n in bodies], dtype=np.intp)
        self._site_ids = np.array([model.site(n).id for n in sites], dtype=np.intp)
        self._geom_ids = np.array([model.geom(n).id for n in reads.geoms], dtype=np.intp)
        self.reads = reads
        self.frame.joint_address = {j: int(model.joint(j).qposadr[0]) for j in reads.joints}
        # Views of each env's MjData, made once: the arrays live as long as the env.
        self._models_datas = [(env.model, env.data) for env in envs]
        self._mocap_views = [env.data.mocap_pos for env in envs]
        self._ctrl_views = [env.data.ctrl for env in envs]
        data = [env.data for env in envs]
        self._xpos = [d.xpos for d in data]
        self._xquat = [d.xquat for d in data]
        self._site_xpos = [d.site_xpos for d in data]
        self._site_xmat = [d.site_xmat for d in data]
        self._geom_xpos = [d.geom_xpos for d in data]
        self._geom_xmat = [d.geom_xmat for d in data]
        self._qpos = [d.qpos for d in data]
        self._mocap = np.empty((self.k, 3))
        self._prev = np.empty((self.k, 18))
        self._low = np.empty((self.k, 39))
        self._high = np.empty((self.k, 39))
        self._goal = np.empty((self.k, 3))
        self._steps = 0
        self.episode: Episode | None = None

    def reset(self, task: object) -> np.ndarray:
        """Meta-World's `set_task` and `reset` on every env; the first observations (K, 39)."""
        obs = np.empty((self.k, 39))
        for e, env in enumerate(self.envs):
            env.set_task(task)
            obs[e] = self._reset_one(env)
            self._mocap[e] = env.data.mocap_pos[0]
            self._prev[e] = env._prev_obs
            space = env.sawyer_observation_space
            self._low[e], self._high[e] = space.low, space.high
            self._goal[e] = 0.0 if env._partially_observable else env._get_pos_goal()
        self.episode = self.definition.episode(self.envs)
        self._steps = 0
        return obs

    def _reset_one(self, env: Any) -> np.ndarray:
        """Meta-World's `reset`, less its first `reset_model`: Meta-World calls `reset_model`,
        then gymnasium's `reset`, which clears MjData (`mj_resetData`) and calls `reset_model`
        again, from the same frozen task vector. Where `reset_model` moves no body of the
        model, the second call redoes all the first did, so the first (50 physics steps of
        the hand's reset) is skipped (`ClassDefinition.single_reset`; the replay shows the
        same bits)."""
        if not self.definition.single_reset:
            obs: np.ndarray = env.reset()[0]
            return obs
        env.curr_path_length = 0
        mujoco.mj_resetData(env.model, env.data)
        obs = np.asarray(env.reset_model(), dtype=np.float64)
        env._prev_obs = obs[:18].copy()
        obs[18:36] = env._prev_obs
        return obs

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of every env: observations (K, 39), rewards (K,), success (K,) bool."""
        if self.episode is None or self._steps >= self.max_path_length:
            raise ValueError("You must reset the env manually once truncate==True")
        # Meta-World's set_xyz_action, over K (the action keeps its dtype, as there; np.clip's
        # minimum and maximum, without its per-call overhead).
        delta = np.minimum(np.maximum(actions[:, :3], -1), 1) * self.action_scale
        mocap = np.minimum(np.maximum(self._mocap + delta, self.mocap_low), self.mocap_high)
        self._mocap = mocap
        control = np.empty((self.k, 2))
        control[:, 0], control[:, 1] = actions[:, 3], -actions[:, 3]
        for e, (model, data) in enumerate(self._models_datas):
            self._mocap_views[e][0] = mocap[e]
            self._ctrl_views[e][:] = control[e]
            mujoco.mj_step(model, data, nstep=self.frame_skip)
            mujoco.mj_forward(model, data)
        # Everything the task reads, gathered from the K envs in one copy per array.
        frame = self.frame
        frame.body_pos = np.array(self._xpos)[:, self._body_ids]
        frame.site_pos = np.array(self._site_xpos)[:, self._site_ids]
        if self._geom_ids.size:
            frame.geom_pos = np.array(self._geom_xpos)[:, self._geom_ids]
            frame.geom_mat = np.array(self._geom_xmat)[:, self._geom_ids]
        if self.reads.joints:
            frame.qpos = np.array(self._qpos)
        if self.reads.body_quaternions:
            frame.body_quat = np.array(self._xquat)[:, self._body_ids]
        if self.reads.site_matrices:
            frame.site_mat = np.array(self._site_xmat)[:, self._site_ids]
        frame.gathered()
        self._steps += 1
        obs = self._observe()
        reward, success = self.definition.evaluate(frame, obs, actions, self.episode)
        return obs, reward, success

    def _observe(self) -> np.ndarray:
        """Meta-World's `_get_obs`, clipped to the observation space, over K."""
        frame = self.frame
        apart = norm(frame.body("rightclaw") - frame.body("leftclaw"))
        position, quaternion = self.definition.observe_object(frame)
        gripper = np.minimum(np.maximum(apart / 0.1, 0.0), 1.0)[:, None]
        padding = np.zeros((self.k, OBS_OBJECT_LEN - 7))
        current = (frame.body("hand"), gripper, position, quaternion, padding)
        obs = np.concatenate((*current, self._prev, self._goal), axis=1)
        self._prev = obs[:, 0:18]  # unclipped, as Meta-World keeps it; obs is not returned
        clipped: np.ndarray = np.minimum(np.maximum(obs, self._low), self._high)
        return clipped
