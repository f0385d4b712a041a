"""The learner actor: the core `MetaLearner` in its own Ray process, and a local proxy for it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import ray
import torch

from core.run.experiment import LEARNER_METHODS
from core.run.learner import LEARNER_THREADS, MetaLearner
from core.specs.model import ExperimentSpec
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
    """`core.run.experiment.Learner` over Ray: each method the protocol declares is called on the
    actor and waited for, so a method added to the protocol is forwarded with no line here.
    It can be rebuilt from a state after its actor died."""

    def __init__(self, spec: ExperimentSpec, threads: int = LEARNER_THREADS) -> None:
        self.spec = spec
        self.threads = threads
        self.actor = RemoteLearnerActor.remote(spec, self.threads)

    def __getattr__(self, name: str) -> Callable[..., Any]:
        # Only for names not found on the proxy itself, so never for actor, replace, ...
        if name not in LEARNER_METHODS:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        method = getattr(self.actor, name)

        def call(*args: Any, **kwargs: Any) -> Any:
            return ray.get(method.remote(*args, **kwargs))

        return call

    def replace(self, state: dict[str, Any]) -> None:
        """A fresh actor holding `state` (after the old one died)."""
        ray.kill(self.actor)
        self.actor = RemoteLearnerActor.remote(self.spec, self.threads)
        ray.get(self.actor.load_state_dict.remote(state))

    def shutdown(self) -> None:
        ray.kill(self.actor)
