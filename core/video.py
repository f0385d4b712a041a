"""A video of a trained policy on a held-out goal: one episode before adaptation, one after.

The episodes are those of the per-goal count (core/evaluation.py) for that goal: the same
slot, phases and action noise, K episodes with theta, the experiment's inner step, K
episodes with theta'. The first episode of each group is rendered offscreen by MuJoCo
(Meta-World's `rgb_array` mode; `MUJOCO_GL=egl` or `osmesa` on a machine without a display),
every `every`-th step, with its success so far written on the frame. Rendering only reads
the simulation, so the episodes are the same as without it.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from core.envs import Benchmark, EpisodeEnvs, TaskRef
from core.evaluation import trained_learner
from core.policy import NumpyParams
from core.sampling import EpisodeBatch, Phase, SeedKey, collect_episodes
from core.spec import ExperimentSpec


@dataclass(frozen=True)
class Episode:
    label: str  # "before adaptation" or "adapted"
    frames: list[np.ndarray]  # RGB uint8 [size, size, 3], the success so far on each
    success: bool  # info["success"] at any step: what the per-goal count counts
    episode_return: float


def frame_indices(max_episode_steps: int, every: int) -> list[int]:
    """The steps rendered: every `every`-th one, and the last."""
    return sorted({*range(0, max_episode_steps, every), max_episode_steps - 1})


def annotate(frame: np.ndarray, text: str, success: bool) -> np.ndarray:
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, image.width, 16), fill=(0, 110, 0) if success else (40, 40, 40))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(image)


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
    shown.mujoco_renderer.width = shown.mujoco_renderer.height = size
    policy = spec.policy_config()
    steps = set(frame_indices(spec.max_episode_steps, every))
    learner = trained_learner(spec, theta)

    def episode(label: str, params: NumpyParams, phase: Phase) -> tuple[Episode, EpisodeBatch]:
        frames: list[np.ndarray] = []

        def watch(t: int, env: object, success: bool) -> None:
            if t in steps:
                text = f"goal {goal}, {label}: {'success' if success else 'no success yet'}"
                frames.append(annotate(shown.render(), text, success))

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
