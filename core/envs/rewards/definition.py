"""What a covered class is: what its step reads from MuJoCo, where its object is, and the
per-episode constants its reward reads after each reset."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from core.envs.rewards.frame import Frame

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
