"""Drive one experiment on Ray, epoch by epoch, surviving dead actors.

The runner owns the actors of one experiment (created once, not per epoch) and the
learner's state as of the last finished epoch. A dead rollout actor is replaced inside
the sampler; a dead learner is replaced from that state and the epoch re-run, which
gives the same numbers because every random draw is a function of (seed, epoch, ...).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

from ray.exceptions import RayActorError

from core.run.experiment import run_epochs
from core.run.learner import LEARNER_THREADS
from core.run.metrics import EpochMetrics
from core.specs.model import ExperimentSpec
from workers.cluster import Reservation, rollout_actor_count
from workers.learner import RemoteLearner
from workers.rollout import RaySampler

log = logging.getLogger(__name__)


class ExperimentRunner:
    def __init__(
        self,
        spec: ExperimentSpec,
        rollout_workers: int | None = None,
        reservation: Reservation | None = None,
        learner_threads: int = LEARNER_THREADS,
        max_learner_restarts: int = 3,
    ) -> None:
        """One rollout actor per CPU of `reservation`, else `rollout_workers` (capped)."""
        self.spec = spec
        if reservation is not None:
            self.sampler = RaySampler(spec.sampler_config(), reservation.size, reservation)
        else:
            self.sampler = RaySampler(spec.sampler_config(), rollout_actor_count(rollout_workers))
        self.learner = RemoteLearner(spec, learner_threads)
        self.max_learner_restarts = max_learner_restarts
        self.learner_restarts = 0
        self.next_epoch = 0
        self.state: dict[str, Any] = self.learner.state_dict()

    def restore(self, state: dict[str, Any], next_epoch: int) -> None:
        """Continue from a checkpoint: the learner state after epoch `next_epoch - 1`."""
        self.learner.load_state_dict(state)
        self.state, self.next_epoch = state, next_epoch

    def epochs(self) -> Iterator[EpochMetrics]:
        """Yield each epoch's metrics; `self.state` is the state after the yielded epoch."""
        while self.next_epoch < self.spec.epochs:
            try:
                for metrics in run_epochs(self.spec, self.sampler, self.learner, self.next_epoch):
                    self.state = self.learner.state_dict()
                    self.next_epoch = metrics.epoch + 1
                    yield metrics
            except RayActorError as error:
                if self.learner_restarts >= self.max_learner_restarts:
                    died = self.learner_restarts + 1
                    raise RuntimeError(f"the learner died {died} times: {error}") from error
                self.learner_restarts += 1
                log.warning("learner died in epoch %d (%s); replacing it", self.next_epoch, error)
                self.learner.replace(self.state)

    def close(self) -> None:
        self.sampler.shutdown()
        self.learner.shutdown()

    def __enter__(self) -> ExperimentRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
