"""Videos of a policy: the per-goal count's own episodes, rendered offscreen by MuJoCo."""

import io
from itertools import pairwise

import numpy as np
from PIL import Image

from core.algo.policy import init_params, to_numpy
from core.algo.sampling import Phase
from core.envs.tasks import GOALS_PER_CLASS, TaskRef, set_classes
from core.run.evaluation import trained_learner
from core.run.experiment import adapt_and_sample, local_sampler
from core.run.video import caption, frame_indices, record, to_gif
from tests.core.conftest import tiny_spec


def test_a_video_shows_the_per_goal_counts_episodes_frame_by_frame():
    spec = tiny_spec(episodes_per_task=2, max_episode_steps=40)
    theta = to_numpy(init_params(spec.policy_config(), 3))
    before, after = record(spec, theta, goal=3, every=10, size=96)
    assert frame_indices(40, 10) == [0, 10, 20, 30, 39]
    for episode in (before, after):
        assert len(episode.frames) == 5 and episode.frames[0].shape == (96, 96, 3)
        moved = [np.abs(a.astype(int) - b).mean() for a, b in pairwise(episode.frames)]
        assert all(m > 0 for m in moved), moved  # the arm moves: every frame differs
    # The same episodes as the per-goal count's for goal 3: same returns, same success flags.
    learner = trained_learner(spec, theta)
    goals = [TaskRef("test", i) for i in range(GOALS_PER_CLASS)]
    phases = (Phase.EVALUATE_PRE, Phase.EVALUATE_POST)
    pre, post = adapt_and_sample(spec, local_sampler(spec), learner, goals, 0, phases)
    assert before.episode_return == float(pre[3].rewards[0].sum())
    assert after.episode_return == float(post[3].rewards[0].sum())
    assert (before.success, after.success) == (
        bool(pre[3].successes[0]),
        bool(post[3].successes[0]),
    )
    gif = Image.open(io.BytesIO(to_gif([before, after])))
    assert gif.n_frames == 10
    # The goal is drawn green, which nothing else in the scene is (it was red, like the arm).
    first = before.frames[0].astype(int)
    green = (first[..., 1] > 150) & (first[..., 0] < 100) & (first[..., 2] < 100)
    assert green.sum() > 0


def test_a_frame_names_the_held_out_class_and_goal():
    assert caption("reach-v3", 3, "adapted", True) == (
        "reach-v3, held-out goal 3",
        "adapted: success",
    )
    second = set_classes("ML10", "test")[1]
    assert caption("ML10", GOALS_PER_CLASS + 7, "before adaptation", False) == (
        f"{second}, its goal 7",
        "before adaptation: no success yet",
    )
