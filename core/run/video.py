"""A video of a trained policy on a held-out goal: one episode before adaptation, one after.

The episodes are those of the per-goal count (core/run/evaluation.py) for that goal: the same
slot, phases and action noise, K episodes with theta, the experiment's inner step, K
episodes with theta'. The first episode of each group is rendered offscreen by MuJoCo
(Meta-World's `rgb_array` mode; `MUJOCO_GL=egl` or `osmesa` on a machine without a display),
every `every`-th step, with its held-out class, goal and success so far written on the frame.
Rendering only reads the simulation, so the episodes are the same as without it; the goal's
site is drawn larger (`mark_goal`), which the physics never looks at.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from core.algo.policy import NumpyParams
from core.algo.sampling import EpisodeBatch, Phase, SeedKey, collect_episodes
from core.envs.tasks import GOALS_PER_CLASS, Benchmark, EpisodeEnvs, TaskRef, set_classes
from core.run.evaluation import trained_learner
from core.specs.model import ExperimentSpec


@dataclass(frozen=True)
class Episode:
    label: str  # "before adaptation" or "adapted"
    frames: list[np.ndarray]  # RGB uint8 [size, size, 3], the success so far on each
    success: bool  # info["success"] at any step: what the per-goal count counts
    episode_return: float


def frame_indices(max_episode_steps: int, every: int) -> list[int]:
    """The steps rendered: every `every`-th one, and the last."""
    return sorted({*range(0, max_episode_steps, every), max_episode_steps - 1})


def caption(task: str, goal: int, label: str, success: bool) -> tuple[str, str]:
    """A frame's two lines: which held-out goal (of which class, in a task set), then the
    phase and the success so far."""
    classes = set_classes(task, "test")
    if len(classes) == 1:
        where = f"{task}, held-out goal {goal}"
    else:
        where = f"{classes[goal // GOALS_PER_CLASS]}, its goal {goal % GOALS_PER_CLASS}"
    return where, f"{label}: {'success' if success else 'no success yet'}"


def annotate(frame: np.ndarray, lines: tuple[str, str], success: bool) -> np.ndarray:
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, image.width, 28), fill=(0, 110, 0) if success else (40, 40, 40))
    for row, text in enumerate(lines):
        draw.text((4, 2 + 13 * row), text, fill=(255, 255, 255))
    return np.asarray(image)


GOAL_MARKER_SCALE = 2.5  # Meta-World's goal sites are 1-2 cm: a few pixels at 240 px
# Green, opaque: Meta-World's red goal site vanished against the Sawyer arm's red.
GOAL_MARKER_RGBA = (0.1, 0.85, 0.2, 1.0)


def mark_goal(env: object) -> None:
    """The goal's site larger, green and opaque on this env's model. A site is a marker: no
    contact, no mass, so the episode is the same as without it."""
    model = env.unwrapped.model  # type: ignore[attr-defined]
    try:
        site = model.site("goal")
    except KeyError:  # an env whose goal has no site of that name: left as it is
        return
    site.size[:] = site.size * GOAL_MARKER_SCALE
    site.rgba[:] = GOAL_MARKER_RGBA


def record(
    spec: ExperimentSpec, theta: NumpyParams, goal: int, every: int = 10, size: int = 240
) -> list[Episode]:
    """The first episode before and after adaptation on ML1 test goal `goal`."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen; read when the renderer starts
    group, task = EpisodeEnvs(Benchmark(spec.env_config()), spec.episodes_per_task).for_task(
        TaskRef("test", goal)
    )
    shown = group.envs[0]
    shown.render_mode = "rgb_array"
    mark_goal(shown)
    shown.mujoco_renderer.width = shown.mujoco_renderer.height = size
    policy = spec.policy_config()
    steps = set(frame_indices(spec.max_episode_steps, every))
    learner = trained_learner(spec, theta)

    def episode(label: str, params: NumpyParams, phase: Phase) -> tuple[Episode, EpisodeBatch]:
        frames: list[np.ndarray] = []

        def watch(t: int, env: object, success: bool) -> None:
            if t in steps:
                lines = caption(spec.task, goal, label, success)
                frames.append(annotate(shown.render(), lines, success))

        # Slot `goal` of epoch 0: the per-goal count's episodes of this goal.
        key = SeedKey(spec.seed, 0, phase, goal)
        batch = collect_episodes(group, task, policy, params, key, spec.max_episode_steps, watch)
        first = Episode(label, frames, bool(batch.successes[0]), float(batch.rewards[0].sum()))
        return first, batch

    before, pre = episode("before adaptation", learner.policy_params(), Phase.EVALUATE_PRE)
    (adapted_theta,) = learner.adapt([pre])
    after, _ = episode("adapted", adapted_theta, Phase.EVALUATE_POST)
    shown.close()
    return [before, after]


def to_gif(episodes: list[Episode], frame_ms: int = 100) -> bytes:
    """The episodes one after the other as an animated GIF (Pillow)."""
    frames = [Image.fromarray(f) for e in episodes for f in e.frames]
    buffer = io.BytesIO()
    frames[0].save(
        buffer, format="GIF", save_all=True, append_images=frames[1:], duration=frame_ms, loop=0
    )
    return buffer.getvalue()
