"""Rollout actors and the sampler that spreads episode groups over them.

An actor builds its benchmark once and K environments of each class it meets, then collects
whole episode groups (K episodes of one task in lock-step) for parameters it is handed by
object ref.
The sampler keeps every actor busy with one group at a time, so faster actors take more
groups, and queues a task's second group (after adaptation) as soon as its first is done,
with no barrier between the phases. A group's episodes depend only on its `SeedKey`, so
neither the split, nor the order, nor a re-run after an actor death changes a number.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import Any

import ray
import torch
from ray.exceptions import RayActorError

from core.algo.policy import NumpyParams
from core.algo.sampling import (
    EpisodeBatch,
    FollowUp,
    RolloutRequest,
    SamplerConfig,
    SeedKey,
    collect_episodes,
)
from core.envs.tasks import Benchmark, EpisodeEnvs, TaskRef
from workers.cluster import ACTOR_RUNTIME_ENV, Reservation

log = logging.getLogger(__name__)


class RolloutActor:
    def __init__(self, config: SamplerConfig) -> None:
        torch.set_num_threads(1)  # one env loop per core; intra-op threads only contend
        self.policy = config.policy
        self.max_steps = config.max_episode_steps
        self.envs = EpisodeEnvs(Benchmark(config.envs), config.episodes)
        # (group, start, end) of the latest groups, on the node's monotonic clock: what each
        # actor did when, for diagnostics and the scheduling test.
        self.spans: deque[tuple[SeedKey, float, float]] = deque(maxlen=256)

    def sample(
        self,
        task: TaskRef,
        seed: SeedKey,
        params: NumpyParams,
        episodes: int | None = None,
        mean_action: bool = False,
    ) -> EpisodeBatch:
        start = time.monotonic()
        group, env_task = self.envs.for_task(task, episodes)
        batch = collect_episodes(
            group, env_task, self.policy, params, seed, self.max_steps, mean_action=mean_action
        )
        self.spans.append((seed, start, time.monotonic()))
        return batch

    def prepare(self, task: TaskRef) -> None:
        """Build the K envs of the task's class now, so that no timed group pays for them."""
        self.envs.for_task(task)

    def recent_spans(self) -> list[tuple[SeedKey, float, float]]:
        return list(self.spans)

    def node_id(self) -> str:
        return ray.get_runtime_context().get_node_id()


RemoteRolloutActor: Any = ray.remote(num_cpus=1, runtime_env=ACTOR_RUNTIME_ENV)(  # loosely typed
    RolloutActor
)


class RaySampler:
    """A pool of rollout actors for one experiment; implements `core.algo.sampling.Sampler`.

    With a reservation, actor i (and any replacement of it) runs on the reservation's CPU i.
    """

    def __init__(
        self,
        config: SamplerConfig,
        n_workers: int,
        reservation: Reservation | None = None,
        max_replacements: int = 5,
    ) -> None:
        self.config = config
        self.reservation = reservation
        self.workers = [self._start(i) for i in range(n_workers)]
        self.replacements_left = max_replacements
        self.replacements = 0

    def _start(self, index: int) -> ray.actor.ActorHandle:
        if self.reservation is None:
            return RemoteRolloutActor.remote(self.config)
        options = self.reservation.actor_options(index)
        return RemoteRolloutActor.options(**options).remote(self.config)

    def _replace(self, index: int, error: Exception) -> None:
        if self.replacements_left <= 0:
            raise RuntimeError(f"rollout actors keep dying; giving up: {error}") from error
        self.replacements_left -= 1
        self.replacements += 1
        log.warning("rollout actor %d died (%s); starting a replacement", index, error)
        self.workers[index] = self._start(index)

    def sample(self, requests: list[RolloutRequest]) -> list[EpisodeBatch]:
        return self._collect(requests, None)

    def sample_then(
        self, requests: list[RolloutRequest], follow_up: FollowUp
    ) -> tuple[list[EpisodeBatch], list[EpisodeBatch]]:
        results = self._collect(requests, follow_up)
        return results[: len(requests)], results[len(requests) :]

    def _collect(
        self, requests: list[RolloutRequest], follow_up: FollowUp | None
    ) -> list[EpisodeBatch]:
        """Every request's episodes, then (with `follow_up`) every follow-up's, in one list.

        A free actor takes the oldest queued group. A follow-up is queued when its request
        is done, after the actor that did it has been given its next group, so the actors
        work while the follow-up is made (an adaptation, on the learner).
        """
        n = len(requests)
        jobs = dict(enumerate(requests))  # i < n: a request; n + i: the follow-up of i
        pending = deque(range(n))
        idle = deque(range(len(self.workers)))
        results: list[EpisodeBatch | None] = [None] * (n if follow_up is None else 2 * n)
        in_flight: dict[ray.ObjectRef, tuple[int, int]] = {}  # call -> (worker, job)
        # Each distinct parameter set goes to the object store once.
        refs: dict[int, ray.ObjectRef] = {}

        def dispatch() -> None:
            while idle and pending:
                worker, job = idle.popleft(), pending.popleft()
                r = jobs[job]
                if id(r.params) not in refs:
                    refs[id(r.params)] = ray.put(r.params)
                call: ray.ObjectRef[EpisodeBatch] = self.workers[worker].sample.remote(
                    r.task, r.seed, refs[id(r.params)], r.episodes, r.mean_action
                )
                in_flight[call] = (worker, job)

        dispatch()
        while in_flight:
            done, _ = ray.wait(list(in_flight), num_returns=1)
            worker, job = in_flight.pop(done[0])
            try:
                results[job] = ray.get(done[0])
            except RayActorError as error:
                pending.appendleft(job)
                self._replace(worker, error)
            idle.append(worker)
            dispatch()
            batch = results[job]
            if follow_up is not None and job < n and batch is not None:
                jobs[n + job] = follow_up(job, batch)
                pending.append(n + job)
                dispatch()
        return results  # type: ignore[return-value]

    def prepare(self, task: TaskRef) -> None:
        """Every actor builds the envs of the task's class (benchmarks time warm actors, as
        an experiment's epochs after its first run on them)."""
        ray.get([w.prepare.remote(task) for w in self.workers])

    def node_ids(self) -> list[str]:
        return ray.get([w.node_id.remote() for w in self.workers])

    def shutdown(self) -> None:
        for w in self.workers:
            ray.kill(w)
        self.workers = []
