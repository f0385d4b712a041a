"""Meta-World ML1: the 50 train tasks, the 50 held-out test tasks, and the environments.

Tasks are addressed by `TaskRef(split, index)` into the benchmark's own lists, so a task
never has to be built from (pickled) user input and every process that builds the same
benchmark from the same seed agrees on what task 7 of "train" is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import metaworld

from core import streams
from core.fast_env import accelerate

Split = Literal["train", "test"]
N_ML1_TASKS = 50  # ML1 has 50 train and 50 test tasks for every environment


@dataclass(frozen=True)
class TaskRef:
    split: Split
    index: int


class ML1Benchmark:
    """One ML1 environment family built from one seed (goal positions depend on it)."""

    def __init__(self, task_name: str, seed: int, env_backend: str = "metaworld") -> None:
        self.task_name = task_name
        self.fast = env_backend == "fast"
        self._ml1 = metaworld.ML1(task_name, seed=seed)
        self._tasks = {"train": list(self._ml1.train_tasks), "test": list(self._ml1.test_tasks)}

    def n_tasks(self, split: Split) -> int:
        return len(self._tasks[split])

    def task(self, ref: TaskRef) -> metaworld.Task:
        return self._tasks[ref.split][ref.index]

    def make_env(self) -> metaworld.SawyerXYZEnv:
        """A fresh environment; `set_task` it before each episode (cheap, unlike building)."""
        # ML1's train and test classes are the same class; the split lives in the task data.
        env = self._ml1.train_classes[self.task_name]()
        return accelerate(env) if self.fast else env


def sample_train_tasks(
    n_train_tasks: int, meta_batch_size: int, seed: int, epoch: int
) -> list[TaskRef]:
    """The epoch's meta-batch: distinct train tasks, a pure function of (seed, epoch).

    Deriving the draw from (seed, epoch) instead of a running generator means a resumed run
    draws the same tasks without having to checkpoint any RNG.
    """
    rng = streams.task_draw(seed, epoch)
    replace = meta_batch_size > n_train_tasks
    picks = rng.choice(n_train_tasks, size=meta_batch_size, replace=replace)
    return [TaskRef("train", int(i)) for i in picks]


def choose_test_tasks(n_test_tasks_available: int, n_test_tasks: int, seed: int) -> list[TaskRef]:
    """The experiment's fixed held-out tasks for meta-test."""
    rng = streams.test_tasks(seed)
    picks = rng.permutation(n_test_tasks_available)[:n_test_tasks]
    return [TaskRef("test", int(i)) for i in sorted(picks)]
