"""The learner actor: the core `MetaLearner` in its own Ray process, and a local proxy for it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import ray
import torch

from core.learner import LEARNER_THREADS, MetaLearner, UpdateStats
from core.policy import NumpyParams
from core.sampling import EpisodeBatch
from core.spec import ExperimentSpec
from workers.cluster import ACTOR_RUNTIME_ENV


class LearnerActor(MetaLearner):
    def __init__(self, spec: ExperimentSpec, threads: int) -> None:
        torch.set_num_threads(threads)
        super().__init__(spec)


# num_cpus=0: learning and sampling alternate, so the learner must not hold a core the
# rollout actors need.
RemoteLearnerActor: Any = ray.remote(num_cpus=0, runtime_env=ACTOR_RUNTIME_ENV)(  # loosely typed
    LearnerActor
)


class RemoteLearner:
    """Implements `core.experiment.Learner` by calling the actor; can be rebuilt from a state."""

    def __init__(self, spec: ExperimentSpec, threads: int = LEARNER_THREADS) -> None:
        self.spec = spec
        self.threads = threads
        self.actor = RemoteLearnerActor.remote(spec, self.threads)

    def policy_params(self) -> NumpyParams:
        return ray.get(self.actor.policy_params.remote())

    def adapt(
        self,
        batches: list[EpisodeBatch],
        keep: int | None = None,
        slots: Sequence[int] | None = None,
    ) -> list[NumpyParams]:
        return ray.get(self.actor.adapt.remote(batches, keep, slots))

    def meta_update(
        self, post: list[EpisodeBatch], epoch: int, task_indices: list[int]
    ) -> UpdateStats:
        return ray.get(self.actor.meta_update.remote(post, epoch, task_indices))

    def state_dict(self) -> dict[str, Any]:
        return ray.get(self.actor.state_dict.remote())

    def load_state_dict(self, state: dict[str, Any]) -> None:
        ray.get(self.actor.load_state_dict.remote(state))

    def replace(self, state: dict[str, Any]) -> None:
        """A fresh actor holding `state` (after the old one died)."""
        ray.kill(self.actor)
        self.actor = RemoteLearnerActor.remote(self.spec, self.threads)
        self.load_state_dict(state)

    def shutdown(self) -> None:
        ray.kill(self.actor)
