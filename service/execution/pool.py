"""The worker pool: claims queued experiments and runs them on Ray, epoch by epoch.

Slot threads (`max_running` of them; `auto`: as many as the cluster's CPUs hold, times
`experiments_per_cpu`) each run one experiment at a time: when the queue has work, a slot
reserves the experiment's rollout CPUs (or its share of them) on the cluster, and claims only
once they are placed, so experiments run as many at once as the cluster holds and the rest
stay queued. A heartbeat thread keeps the leases alive during
long epochs and returns expired leases (of dead pools) to the queue. Only this module writes
results; the Ray actors never touch the database.
"""

from __future__ import annotations

import logging
import threading
import uuid
from typing import Any

from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

from core.specs.model import ExperimentSpec
from service import provenance
from service.settings import Settings
from service.storage import checkpoints, queue, results
from service.storage.models import Experiment
from service.storage.status import Status
from workers.cluster import Cluster, Reservation
from workers.runner import ExperimentRunner

log = logging.getLogger(__name__)

RAY_LOST = "the Ray runtime was lost"
DATABASE_FAILED = "a database write failed"


class WorkerPool:
    def __init__(
        self, settings: Settings, sessions: sessionmaker[Session], worker_id: str | None = None
    ) -> None:
        self.settings = settings
        self.sessions = sessions
        self.worker_id = worker_id or f"pool-{uuid.uuid4().hex[:12]}"
        self.stopping = threading.Event()
        self.running: dict[int, int] = {}  # experiment id -> slot
        self.ray_up = threading.Event()  # cleared while the Ray runtime is being recovered
        self._lock = threading.Lock()
        self._ray_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self.provenance = provenance.provenance()  # the code this process loaded
        self.cluster = Cluster(
            settings.ray_address,
            settings.ray_num_cpus,
            settings.rollout_workers,
            settings.experiments_per_cpu,
        )

    # -- lifecycle -------------------------------------------------------------------------

    def start(self) -> None:
        self.cluster.connect()
        self.ray_up.set()
        with self.sessions() as session:
            requeued = queue.requeue_expired(session, self.settings.max_attempts)
        if requeued:
            log.info("returned expired experiments %s to the queue", requeued)
        self._threads = [
            threading.Thread(target=self._heartbeat_loop, name="heartbeat", daemon=True)
        ]
        slots = self.slot_count()
        self._threads += [
            threading.Thread(target=self._slot_loop, args=(slot,), name=f"slot-{slot}", daemon=True)
            for slot in range(slots)
        ]
        for thread in self._threads:
            thread.start()
        # The line to wait for: the API answers before the pool is up (Ray takes seconds).
        log.info("ready: worker pool %s started with %d slots", self.worker_id, slots)

    def slot_count(self) -> int:
        """`max_running`, or for `auto` as many experiments as the cluster's CPUs hold at
        their size, each CPU shared by `experiments_per_cpu`; idle slots each poll the queue."""
        max_running = self.settings.max_running
        if max_running != "auto":
            return max_running
        return self.cluster.experiments_that_fit()

    def stop(self, timeout: float | None = None) -> None:
        """Finish the running epochs, checkpoint, release the leases, and return."""
        self.stopping.set()
        for thread in self._threads:
            thread.join(timeout)

    # -- loops -----------------------------------------------------------------------------

    def _heartbeat_loop(self) -> None:
        s = self.settings
        while not self.stopping.wait(s.heartbeat_seconds):
            try:
                with self.sessions() as session:
                    with self._lock:
                        ids = list(self.running)
                    queue.heartbeat(session, self.worker_id, ids, s.lease_seconds)
                    queue.requeue_expired(session, s.max_attempts)
            except Exception:  # the database may be briefly unavailable; try again next beat
                log.exception("heartbeat failed")

    def _slot_loop(self, slot: int) -> None:
        reservation: Reservation | None = None
        while not self.stopping.is_set():
            if not self.ray_up.is_set():  # nothing is claimed while Ray is being recovered
                self.stopping.wait(self.settings.poll_seconds)
                continue
            experiment = None
            try:
                reservation = reservation or self._reserve_if_queued()
                # Pending (the cluster is full): stays reserved-pending, nothing is claimed.
                if reservation is not None and reservation.wait(self.settings.poll_seconds):
                    with self.sessions() as session:
                        experiment = queue.claim_next(
                            session,
                            self.worker_id,
                            self.settings.lease_seconds,
                            provenance.of_claim(self.provenance),
                        )
                    if experiment is None:  # another pool was faster
                        reservation = self._released(reservation)
            except Exception:
                log.exception("reserving or claiming failed")
                reservation = self._released(reservation)
            if experiment is None:
                if reservation is None:
                    self.stopping.wait(self.settings.poll_seconds)
                continue
            with self._lock:
                self.running[experiment.id] = slot
            try:
                assert reservation is not None
                self.run_experiment(experiment, reservation)
            finally:
                reservation = self._released(reservation)
                with self._lock:
                    self.running.pop(experiment.id, None)
        self._released(reservation)

    def _reserve_if_queued(self) -> Reservation | None:
        """Ask the cluster for one experiment's rollout CPUs, if the queue holds work. A node
        that joined since with other versions stops all claims until it leaves."""
        with self.sessions() as session:
            if queue.count_queued(session) == 0:
                return None
        return self.cluster.reserve()

    @staticmethod
    def _released(reservation: Reservation | None) -> None:
        if reservation is not None:
            reservation.release()
        return None

    # -- one experiment --------------------------------------------------------------------

    def run_experiment(self, experiment: Experiment, reservation: Reservation) -> None:
        experiment_id = experiment.id
        try:
            spec = experiment.resolved_spec  # in the try: a spec today refuses fails the run
            with self.sessions() as session:
                state, next_epoch = checkpoints.resume_point(session, experiment_id)
            with ExperimentRunner(spec, reservation=reservation) as runner:
                if state is not None:
                    runner.restore(state, next_epoch)
                    log.info("experiment %d resumes at epoch %d", experiment_id, next_epoch)
                else:
                    log.info(
                        "experiment %d starts: %s %s seed %d, %d epochs",
                        experiment_id,
                        spec.task,
                        spec.arm,
                        spec.seed,
                        spec.epochs,
                    )
                status, reason = self._train(experiment_id, spec, runner)
            self._leave(experiment_id, status, reason)
            log.info("experiment %d %s: %s", experiment_id, status, reason)
        except queue.LeaseLostError:
            log.warning("experiment %d: lease lost; another pool owns it now", experiment_id)
        except Exception as error:
            fault = self._infrastructure_fault(error)
            if fault is None:
                log.exception("experiment %d failed", experiment_id)
                self._finish_quietly(experiment_id, Status.FAILED, "error during training", error)
            else:
                # Not the experiment's fault: back to the queue without spending an attempt.
                log.warning("experiment %d: %s (%s); releasing it", experiment_id, fault, error)
                reason = f"{fault} ({type(error).__name__}); will resume from its checkpoint"
                self._finish_quietly(experiment_id, Status.QUEUED, reason, error)
                if fault == RAY_LOST:
                    self._recover_ray()

    def _leave(
        self, experiment_id: int, status: Status, reason: str, error: Exception | None = None
    ) -> None:
        """Back to the queue (released: the attempt is returned) or to a final status."""
        with self.sessions() as session:
            if status is Status.QUEUED:
                queue.release(session, experiment_id, self.worker_id, reason)
            else:
                detail = None if error is None else f"{type(error).__name__}: {error}"
                queue.finish(session, experiment_id, self.worker_id, status, reason, detail)

    def _finish_quietly(
        self, experiment_id: int, status: Status, reason: str, error: Exception
    ) -> None:
        try:
            self._leave(experiment_id, status, reason, error)
        except queue.LeaseLostError:
            pass
        except DBAPIError:  # the database is still failing: the lease runs out instead
            log.exception("experiment %d: could not record %s", experiment_id, status)

    def _infrastructure_fault(self, error: Exception) -> str | None:
        if isinstance(error, DBAPIError):
            return DATABASE_FAILED
        if not self.cluster.alive():
            return RAY_LOST
        return None

    def _recover_ray(self) -> None:
        """Restart the embedded Ray (or rejoin the cluster), with back-off, until it answers."""
        with self._ray_lock:
            if self.cluster.alive():
                return
            self.ray_up.clear()
            delay = 1.0
            while not self.stopping.is_set():
                try:
                    self.cluster.recover()
                    if self.cluster.alive():
                        log.info("the Ray runtime is back")
                        self.ray_up.set()
                        return
                except Exception:
                    log.exception("reconnecting to Ray failed; next try in %.0f s", delay)
                self.stopping.wait(delay)
                delay = min(delay * 2, 60.0)

    def _train(self, experiment_id: int, spec: ExperimentSpec, runner: Any) -> tuple[Status, str]:
        """Run epochs until done, cancelled or stopping; returns (status, reason)."""
        s = self.settings
        for metrics in runner.epochs():
            last = metrics.epoch == spec.epochs - 1
            due = (metrics.epoch + 1) % s.checkpoint_every == 0 or last or self.stopping.is_set()
            due = due or checkpoints.keeps_policy(metrics)  # its policy is kept with the checkpoint
            with self.sessions() as session:
                cancel = results.record_epoch(
                    session,
                    experiment_id,
                    self.worker_id,
                    metrics,
                    s.lease_seconds,
                    runner.state if due else None,
                )
            if cancel and not last:
                return Status.CANCELLED, f"cancelled after epoch {metrics.epoch}"
            if self.stopping.is_set() and not last:
                reason = f"worker pool shut down after epoch {metrics.epoch}; will resume"
                return Status.QUEUED, reason
        return Status.SUCCEEDED, f"finished {spec.epochs} epochs"
