"""Meta-World's benchmarks: ML1 (one env class) and the task sets ML10 and ML45.

ML1 has 50 train goals and 50 held-out goals of one env class. ML10 and ML45 have 50 goals
of each of their 10 or 45 train classes, and 50 of each of 5 held-out classes.

Tasks are addressed by `TaskRef(split, index)` into the benchmark's own lists, so a task
never has to be built from (pickled) user input and every process that builds the same
benchmark from the same seed agrees on what task 7 of "train" is. The lists are ordered by
class (Meta-World's order of the set), then by Meta-World's order of the goals, so task i
belongs to class i // GOALS_PER_CLASS.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import metaworld
import numpy as np
from metaworld.env_dict import ML10_V3, ML45_V3
from metaworld.sawyer_xyz_env import SawyerXYZEnv
from metaworld.types import Task

from core import streams
from core.envs.batched import BatchedEnvs, covered
from core.envs.fast import accelerate

Split = Literal["train", "test"]
EnvBackend = Literal["metaworld", "fast", "batched"]
GOALS_PER_CLASS = 50  # every class of ML1, ML10 and ML45 has 50 train and 50 test goals
# The task sets by name: their train and held-out classes, in Meta-World's order.
TASK_SETS: dict[str, dict[Split, tuple[str, ...]]] = {
    name: {"train": tuple(classes["train"]), "test": tuple(classes["test"])}
    for name, classes in (("ML10", ML10_V3), ("ML45", ML45_V3))
}
MAX_HELD_OUT_CLASSES = max(len(classes["test"]) for classes in TASK_SETS.values())
# An env holds ~21 MB, so a rollout actor keeps the K envs of at most this many classes: all
# 15 of ML10, 3.4 GB with K = 10 (benchmarks/env_memory.py), so its meta-tests rebuild none.
CLASSES_KEPT = 15


def set_classes(task: str, split: Split) -> tuple[str, ...]:
    """The env classes of a task set's split; ML1's one class for an ML1 task."""
    return TASK_SETS[task][split] if task in TASK_SETS else (task,)


def batched_covers(task: str) -> bool:
    """Whether the batched env path defines every class of an ML1 task or a task set."""
    return all(covered(c) for split in ("train", "test") for c in set_classes(task, split))


def default_backend(task: str) -> EnvBackend:
    """A new experiment's env backend: batched where it covers every class, else fast."""
    return "batched" if batched_covers(task) else "fast"


def n_tasks(task: str, split: Split) -> int:
    return GOALS_PER_CLASS * len(set_classes(task, split))


def class_index(ref: TaskRef) -> int:
    """The position of a task's class in `set_classes` of its split."""
    return ref.index // GOALS_PER_CLASS


@dataclass(frozen=True)
class TaskRef:
    split: Split
    index: int


@dataclass(frozen=True)
class EnvConfig:
    """What decides the environments of an experiment."""

    task: str  # an ML1 env name, or a task set (ML10, ML45)
    seed: int  # Meta-World's goal positions depend on it
    backend: EnvBackend


class Benchmark:
    """ML1 of one env class, or a task set, built from one seed."""

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        if config.task in TASK_SETS:
            suite = getattr(metaworld, config.task)(seed=config.seed)
        else:
            suite = metaworld.ML1(config.task, seed=config.seed)
        self._env_classes = {**suite.train_classes, **suite.test_classes}
        self._tasks: dict[Split, list[Task]] = {}
        splits: tuple[tuple[Split, list[Task]], ...] = (
            ("train", suite.train_tasks),
            ("test", suite.test_tasks),
        )
        for split, tasks in splits:
            classes = set_classes(config.task, split)
            # A stable sort: within a class, Meta-World's order of the goals.
            self._tasks[split] = sorted(tasks, key=lambda t: classes.index(t.env_name))
            if len(self._tasks[split]) != n_tasks(config.task, split):
                raise RuntimeError(f"{config.task} {split}: not {GOALS_PER_CLASS} goals a class")

    def n_tasks(self, split: Split) -> int:
        return len(self._tasks[split])

    def task(self, ref: TaskRef) -> Task:
        return self._tasks[ref.split][ref.index]

    def make_env(self, env_class: str) -> SawyerXYZEnv:
        """A fresh environment; `set_task` it before each episode (cheap, unlike building)."""
        env: SawyerXYZEnv = self._env_classes[env_class]()
        if self.config.backend == "fast":
            accelerate(env, env_class)  # in place
        return env

    def group(self, envs: list[Any], env_class: str) -> EnvGroup:
        """These envs of one class as this backend steps them."""
        if self.config.backend == "batched":
            return BatchedEnvs(envs, env_class)
        return StepEach(envs)


class EnvGroup(Protocol):
    """K envs of one class, reset to one task and stepped together."""

    envs: list[Any]

    def reset(self, task: object) -> np.ndarray:
        """Set every env to `task` and reset it: the first observations, (K, obs_dim)."""
        ...

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, action_dim) actions: observations (K, obs_dim), rewards (K,), success (K,)."""
        ...


class StepEach:
    """Meta-World's own `step`, one env after the other (backends metaworld and fast)."""

    def __init__(self, envs: list[Any]) -> None:
        self.envs = envs

    def reset(self, task: object) -> np.ndarray:
        observations = []
        for env in self.envs:
            env.set_task(task)
            observations.append(env.reset()[0])
        return np.array(observations)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        steps = [env.step(action) for env, action in zip(self.envs, actions, strict=True)]
        observations = np.array([obs for obs, *_ in steps])
        rewards = np.array([reward for _, reward, *_ in steps], dtype=np.float64)
        success = np.array([bool(info["success"]) for *_, info in steps])
        return observations, rewards, success


class EpisodeEnvs:
    """K environments of each env class an actor meets, built when the class is first met.

    Episodes of a task run in lock-step on its class's K envs. At most `classes_kept`
    classes are held (the least recently used go); a rebuilt env gives the same episodes,
    since `set_task` and `reset` fix its state.
    """

    def __init__(self, benchmark: Benchmark, k: int, classes_kept: int = CLASSES_KEPT) -> None:
        self.benchmark = benchmark
        self.k = k
        self.classes_kept = classes_kept
        self._pools: OrderedDict[str, list[Any]] = OrderedDict()
        self._groups: dict[tuple[str, int], EnvGroup] = {}

    def for_task(self, ref: TaskRef, episodes: int | None = None) -> tuple[EnvGroup, Task]:
        """`episodes` (default: K) envs of the task's class as one group, and the task to
        reset them to. A pool grows to the most episodes asked of it (a meta-test's, when
        more than K)."""
        task = self.benchmark.task(ref)
        wanted = self.k if episodes is None else episodes
        pool = self._pools.pop(task.env_name, [])
        pool += [self.benchmark.make_env(task.env_name) for _ in range(wanted - len(pool))]
        self._pools[task.env_name] = pool
        while len(self._pools) > self.classes_kept:
            dropped_class, dropped = self._pools.popitem(last=False)
            self._groups = {key: g for key, g in self._groups.items() if key[0] != dropped_class}
            for env in dropped:
                env.close()
        key = (task.env_name, wanted)
        if key not in self._groups:
            self._groups[key] = self.benchmark.group(pool[:wanted], task.env_name)
        return self._groups[key], task


def sample_train_tasks(task: str, meta_batch_size: int, seed: int, epoch: int) -> list[TaskRef]:
    """The epoch's meta-batch, a pure function of (seed, epoch): ML1's distinct goals, or a
    task set's slots going round its train classes in an order drawn each epoch, each class
    with distinct goals.

    Deriving the draw from (seed, epoch) instead of a running generator means a resumed run
    draws the same tasks without having to checkpoint any RNG.
    """
    rng = streams.task_draw(seed, epoch)
    if task not in TASK_SETS:
        replace = meta_batch_size > GOALS_PER_CLASS
        picks = rng.choice(GOALS_PER_CLASS, size=meta_batch_size, replace=replace)
        return [TaskRef("train", int(i)) for i in picks]
    classes = len(set_classes(task, "train"))
    order = rng.permutation(classes)
    goals = [rng.permutation(GOALS_PER_CLASS) for _ in range(classes)]
    slots = [int(order[slot % classes]) for slot in range(meta_batch_size)]
    return [
        TaskRef("train", c * GOALS_PER_CLASS + int(goals[c][slot // classes]))
        for slot, c in enumerate(slots)
    ]


def choose_test_tasks(task: str, n_test_tasks: int, seed: int) -> list[TaskRef]:
    """The experiment's fixed held-out tasks for meta-test: for a task set, as many of each
    held-out class as `n_test_tasks` allows, evenly."""
    rng = streams.test_tasks(seed)
    if task not in TASK_SETS:
        picks = rng.permutation(GOALS_PER_CLASS)[:n_test_tasks]
        return [TaskRef("test", int(i)) for i in sorted(picks)]
    classes = len(set_classes(task, "test"))
    goals = [rng.permutation(GOALS_PER_CLASS) for _ in range(classes)]
    spread = [
        (i % classes) * GOALS_PER_CLASS + int(goals[i % classes][i // classes])
        for i in range(n_test_tasks)
    ]
    return [TaskRef("test", i) for i in sorted(spread)]
