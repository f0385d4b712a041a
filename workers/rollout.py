"""Rollout actors and the sampler that spreads episode groups over them.

An actor builds its ML1 benchmark and its K environments once, then collects whole episode
groups (K episodes of one task in lock-step) for parameters it is handed by object ref.
The sampler keeps every actor busy with one group at a time, so faster actors take more
groups; a group's episodes depend only on its `SeedKey`, so neither the split nor a
re-run after an actor death changes a single number.
"""

from __future__ import annotations

import logging
from collections import deque
from typing import TYPE_CHECKING

import ray
import torch
from ray.exceptions import RayActorError

from core.envs import ML1Benchmark, TaskRef
from core.policy import NumpyParams
from core.sampling import (
    EpisodeBatch,
    Phase,
    RolloutRequest,
    SeedKey,
    collect_episodes,
    post_request,
)
from core.spec import ExperimentSpec

if TYPE_CHECKING:
    from workers.learner import RemoteLearner

log = logging.getLogger(__name__)


class RolloutWorker:
    def __init__(self, spec: ExperimentSpec) -> None:
        torch.set_num_threads(1)  # one env loop per core; intra-op threads only contend
        self.benchmark = ML1Benchmark(spec.task, spec.seed)
        self.policy = spec.policy_config()
        self.max_steps = spec.max_episode_steps
        self.envs = [self.benchmark.make_env() for _ in range(spec.episodes_per_task)]

    def sample(self, task: TaskRef, seed: SeedKey, params: NumpyParams) -> EpisodeBatch:
        return collect_episodes(
            self.envs, self.benchmark.task(task), self.policy, params, seed, self.max_steps
        )

    def node_id(self) -> str:
        return ray.get_runtime_context().get_node_id()


RemoteRolloutWorker = ray.remote(num_cpus=1)(RolloutWorker)


class RaySampler:
    """A pool of rollout actors for one experiment; implements `core.sampling.Sampler`."""

    def __init__(self, spec: ExperimentSpec, n_workers: int, max_replacements: int = 5) -> None:
        self.spec = spec
        self.workers = [RemoteRolloutWorker.remote(spec) for _ in range(n_workers)]
        self.replacements_left = max_replacements
        self.replacements = 0

    def _replace(self, index: int, error: Exception) -> None:
        if self.replacements_left <= 0:
            raise RuntimeError(f"rollout actors keep dying; giving up: {error}") from error
        self.replacements_left -= 1
        self.replacements += 1
        log.warning("rollout actor %d died (%s); starting a replacement", index, error)
        self.workers[index] = RemoteRolloutWorker.remote(self.spec)

    def sample_adapted(
        self, requests: list[RolloutRequest], adapter: RemoteLearner, post_phase: Phase
    ) -> tuple[list[EpisodeBatch], list[EpisodeBatch]]:
        """Pre groups, adaptations and post groups in one stream of calls, no phase barrier.

        Each actor holds one group at a time, taken from a queue that starts with the pre
        groups; when task i's D_i returns, the learner adapts it (the episodes go from the
        object store to the learner, not through this driver) and task i's post group joins
        the queue with theta'_i. A dead rollout actor's group is queued again; a dead
        learner's RayActorError goes to the caller (the runner rebuilds it and re-runs the
        epoch).
        """
        theta_refs: dict[int, ray.ObjectRef] = {}  # each distinct parameter set stored once
        for r in requests:
            if id(r.params) not in theta_refs:
                theta_refs[id(r.params)] = ray.put(r.params)
        n = len(requests)
        pre: list[EpisodeBatch | None] = [None] * n
        post: list[EpisodeBatch | None] = [None] * n
        # a group: (slot, phase, the request, its parameters in the object store)
        queue: deque[tuple[int, str, RolloutRequest, ray.ObjectRef]] = deque(
            (i, "pre", r, theta_refs[id(r.params)]) for i, r in enumerate(requests)
        )
        rollouts: dict[ray.ObjectRef, tuple[int, tuple[int, str, RolloutRequest, ray.ObjectRef]]]
        rollouts = {}  # call -> (actor, group)
        adaptations: dict[ray.ObjectRef, int] = {}  # call -> slot
        idle = list(range(len(self.workers)))

        def dispatch() -> None:
            while idle and queue:
                worker, group = idle.pop(0), queue.popleft()
                _, _, r, params = group
                call = self.workers[worker].sample.remote(r.task, r.seed, params)
                rollouts[call] = (worker, group)

        dispatch()
        while rollouts or adaptations:
            (done,), _ = ray.wait([*rollouts, *adaptations], num_returns=1)
            if done in adaptations:
                slot = adaptations.pop(done)
                adapted = ray.get(done)  # a dead learner raises here
                queue.append(
                    (
                        slot,
                        "post",
                        post_request(requests[slot], adapted, post_phase),
                        ray.put(adapted),
                    )
                )
                dispatch()
                continue
            worker, group = rollouts.pop(done)
            slot, phase, r, _ = group
            try:
                batch = ray.get(done)
            except RayActorError as error:
                queue.appendleft(group)
                self._replace(worker, error)
            else:
                if phase == "pre":
                    pre[slot] = batch
                    adaptations[adapter.adapt_task_async(done, r.seed)] = slot
                else:
                    post[slot] = batch
            idle.append(worker)
            dispatch()
        return pre, post  # type: ignore[return-value]

    def node_ids(self) -> list[str]:
        return ray.get([w.node_id.remote() for w in self.workers])

    def shutdown(self) -> None:
        for w in self.workers:
            ray.kill(w)
        self.workers = []
