"""One experiment, epoch by epoch (docs/ALGORITHM.md, "One epoch"), as a generator of metrics.

The loop is written against two small interfaces, a `Sampler` (who runs the episodes) and
a `Learner` (who holds theta), so the same loop drives the in-process engine and the Ray
workers, and a caller can stop, checkpoint and resume between any two epochs.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import torch

from core.algo.policy import NumpyParams
from core.algo.sampling import (
    EpisodeBatch,
    LocalSampler,
    Phase,
    RolloutRequest,
    Sampler,
    SeedKey,
    mean_return,
    success_rate,
)
from core.envs.tasks import (
    TASK_SETS,
    TaskRef,
    choose_test_tasks,
    class_index,
    sample_train_tasks,
    set_classes,
)
from core.run.learner import LEARNER_THREADS, MetaLearner, UpdateStats
from core.run.metrics import EpochMetrics
from core.specs.model import ExperimentSpec


class Learner(Protocol):
    def policy_params(self) -> NumpyParams: ...
    def adapt(
        self,
        batches: list[EpisodeBatch],
        keep: int | None = None,
        slots: Sequence[int] | None = None,
    ) -> list[NumpyParams]: ...
    def meta_update(
        self, post: list[EpisodeBatch], epoch: int, task_indices: list[int]
    ) -> UpdateStats: ...
    def state_dict(self) -> dict[str, Any]: ...
    def load_state_dict(self, state: dict[str, Any]) -> None: ...


# The learner's interface, as the protocol declares it: what a proxy for a learner elsewhere
# (workers.learner.RemoteLearner, on Ray) forwards.
LEARNER_METHODS = frozenset(
    name for name, member in vars(Learner).items() if callable(member) and not name.startswith("_")
)


MEAN_ACTION_PHASES = frozenset({Phase.TEST_MEAN, Phase.FINAL_MEAN})


def rollout_request(
    spec: ExperimentSpec, task: TaskRef, params: NumpyParams, epoch: int, phase: Phase, slot: int
) -> RolloutRequest:
    """The episode group of meta-batch slot `slot` in (epoch, phase), with `params`: K
    episodes, (test_|final_test_)episodes after adaptation in a meta-test, or one episode
    with the mean action (the env and the policy are then both deterministic: a second
    episode would repeat the first)."""
    episodes = {
        Phase.TEST_POST: spec.test_episodes,
        Phase.FINAL_POST: spec.final_test_episodes,
        **dict.fromkeys(MEAN_ACTION_PHASES, 1),
    }
    seed = SeedKey(spec.seed, epoch, phase, slot)
    return RolloutRequest(task, params, seed, episodes.get(phase), phase in MEAN_ACTION_PHASES)


def adapt_and_sample(
    spec: ExperimentSpec,
    sampler: Sampler,
    learner: Learner,
    tasks: list[TaskRef],
    epoch: int,
    phases: tuple[Phase, Phase],
    adapted: dict[int, NumpyParams] | None = None,
) -> tuple[list[EpisodeBatch], list[EpisodeBatch]]:
    """D_i with theta, then D'_i with theta'_i, for every task (each slot's theta'_i also
    into `adapted`, where given).

    Task i is adapted as soon as D_i arrives and D'_i is collected as soon as an actor is
    free, while other tasks' D_j are still being collected. Meta-train adaptations are kept
    by the learner for the epoch's meta-update.
    """
    theta = learner.policy_params()
    pre_phase, post_phase = phases
    keep = epoch if pre_phase is Phase.TRAIN_PRE else None

    def adapted_request(slot: int, batch: EpisodeBatch) -> RolloutRequest:
        (theta_i,) = learner.adapt([batch], keep=keep, slots=[slot])
        if adapted is not None:
            adapted[slot] = theta_i
        return rollout_request(spec, tasks[slot], theta_i, epoch, post_phase, slot)

    pre_requests = [
        rollout_request(spec, t, theta, epoch, pre_phase, slot) for slot, t in enumerate(tasks)
    ]
    return sampler.sample_then(pre_requests, adapted_request)


def success_by_class(
    spec: ExperimentSpec, tasks: list[TaskRef], batches: list[EpisodeBatch]
) -> tuple[float | None, ...] | None:
    """A task set's success per class of the tasks' split, None for a class none of the
    tasks is of (and None for ML1: one class)."""
    if spec.task not in TASK_SETS or not tasks:
        return None
    classes = set_classes(spec.task, tasks[0].split)
    groups: list[list[EpisodeBatch]] = [[] for _ in classes]
    for task, batch in zip(tasks, batches, strict=True):
        groups[class_index(task)].append(batch)
    return tuple(success_rate(group) if group else None for group in groups)


@dataclass(frozen=True)
class Score:
    success: float
    mean_return: float
    success_by_class: tuple[float | None, ...] | None


def score(spec: ExperimentSpec, tasks: list[TaskRef], batches: list[EpisodeBatch]) -> Score:
    return Score(
        success_rate(batches), mean_return(batches), success_by_class(spec, tasks, batches)
    )


# The phases that score a meta-test: after adaptation with sampled actions, and with the
# mean action; by `test_actions` for the periodic meta-tests, both for the final one.
PERIODIC_PHASES = {
    "sampled": (Phase.TEST_POST,),
    "mean": (Phase.TEST_MEAN,),
    "both": (Phase.TEST_POST, Phase.TEST_MEAN),
}
FINAL_PHASES = (Phase.FINAL_POST, Phase.FINAL_MEAN)


def meta_test(
    spec: ExperimentSpec,
    sampler: Sampler,
    learner: Learner,
    tasks: list[TaskRef],
    epoch: int,
    pre_phase: Phase,
    scored: tuple[Phase, ...],
) -> dict[Phase, Score]:
    """Success and return after one inner step on each held-out task, for each phase in
    `scored`: every phase scores the same adapted theta'_i, adapted once from D_i."""
    adapted: dict[int, NumpyParams] = {}
    first, *more = scored
    _, post = adapt_and_sample(spec, sampler, learner, tasks, epoch, (pre_phase, first), adapted)
    scores = {first: score(spec, tasks, post)}
    for phase in more:
        requests = [
            rollout_request(spec, task, adapted[slot], epoch, phase, slot)
            for slot, task in enumerate(tasks)
        ]
        scores[phase] = score(spec, tasks, sampler.sample(requests))
    return scores


def score_columns(scores: dict[Phase, Score], final: bool) -> dict[str, Any]:
    """A meta-test's metric columns (`test_*` or `final_test_*`), None where not scored."""
    prefix = "final_test" if final else "test"
    sampled, mean = FINAL_PHASES if final else (Phase.TEST_POST, Phase.TEST_MEAN)
    columns: dict[str, Any] = {}
    for phase, suffix in ((sampled, ""), (mean, "_mean_action")):
        got = scores.get(phase)
        columns[f"{prefix}_success{suffix}"] = None if got is None else got.success
        columns[f"{prefix}_return{suffix}"] = None if got is None else got.mean_return
        columns[f"{prefix}_success_by_class{suffix}"] = (
            None if got is None else got.success_by_class
        )
    return columns


def run_epochs(
    spec: ExperimentSpec, sampler: Sampler, learner: Learner, start_epoch: int = 0
) -> Iterator[EpochMetrics]:
    test_tasks = choose_test_tasks(spec.task, spec.n_test_tasks, spec.seed)
    final_tasks = choose_test_tasks(spec.task, spec.final_test_tasks, spec.seed)
    for epoch in range(start_epoch, spec.epochs):
        started = time.perf_counter()
        tasks = sample_train_tasks(spec.task, spec.meta_batch_size, spec.seed, epoch)
        pre, post = adapt_and_sample(
            spec, sampler, learner, tasks, epoch, (Phase.TRAIN_PRE, Phase.TRAIN_POST)
        )
        sampled = time.perf_counter()
        task_indices = [t.index for t in tasks]
        stats = learner.meta_update(post, epoch, task_indices)
        learned = time.perf_counter()

        test: dict[Phase, Score] = {}
        final: dict[Phase, Score] = {}
        if spec.evaluates_at(epoch):
            periodic = PERIODIC_PHASES[spec.test_actions]
            test = meta_test(spec, sampler, learner, test_tasks, epoch, Phase.TEST_PRE, periodic)
        if epoch == spec.epochs - 1 and final_tasks:
            final = meta_test(
                spec, sampler, learner, final_tasks, epoch, Phase.FINAL_PRE, FINAL_PHASES
            )
        finished = time.perf_counter()

        yield EpochMetrics(
            epoch=epoch,
            env_steps=(epoch + 1) * spec.env_steps_per_epoch,
            train_success_pre=success_rate(pre),
            train_success_post=success_rate(post),
            train_return_pre=mean_return(pre),
            train_return_post=mean_return(post),
            sample_seconds=sampled - started,
            learn_seconds=learned - sampled,
            test_seconds=finished - learned,
            epoch_seconds=finished - started,
            train_tasks=tuple(task_indices),
            train_success_by_class=success_by_class(spec, tasks, post),
            train_success_pre_by_class=success_by_class(spec, tasks, pre),
            **score_columns(test, final=False),
            **score_columns(final, final=True),
            **stats.columns(),  # the update's own columns, as the learner gave them
        )


def local_sampler(spec: ExperimentSpec) -> LocalSampler:
    return LocalSampler(spec.sampler_config())


def run_in_process(spec: ExperimentSpec) -> Iterator[EpochMetrics]:
    """The whole experiment in this process: no Ray (tests, debugging, references).

    The learner uses LEARNER_THREADS threads, as on Ray, so both paths agree bit for bit.
    """
    torch.set_num_threads(LEARNER_THREADS)
    learner = MetaLearner(spec)
    yield from run_epochs(spec, local_sampler(spec), learner)
