"""Meta-World's observations, rewards and success checks, written over K envs at once.

Each covered class is a `ClassDefinition` (`definition.py`): what its step reads from MuJoCo
(`Reads`), where its object's position and quaternion come from (`_get_pos_objects`,
`_get_quat_objects`), what its reward needs from each episode's reset (`Episode`, computed
with Meta-World's own scalar code from the env after its reset), and its `evaluate_state`:
Meta-World's `compute_reward` and success check (the v2 rewards, Meta-World's default), with
every `if` on a per-env number as an `np.where` over K. The names follow Meta-World's, so
each function reads beside the method it restates (metaworld/envs/sawyer_*_v3.py, 3.1.1).
What a step reads is a `Frame` (`frame.py`); the shared reward terms are in `shaping.py`,
the row-wise norm and quaternion in `vectors.py`; the classes in `objects.py` (an object the
gripper moves) and `articulated.py` (a joint of the scene).

Only the `success` entry of Meta-World's info comes out: it is the one this project reads.
"""

from core.envs.rewards import articulated, objects
from core.envs.rewards.definition import ClassDefinition, Episode, Reads
from core.envs.rewards.frame import Frame
from core.envs.rewards.vectors import norm

CLASSES: dict[str, ClassDefinition] = {**objects.CLASSES, **articulated.CLASSES}
"""Every class the batched path covers, by its Meta-World name."""

__all__ = ["CLASSES", "ClassDefinition", "Episode", "Frame", "Reads", "norm"]
