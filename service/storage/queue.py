"""Every change of an experiment's status, as small transactions over the database.

An experiment enters the queue in `submissions.py`; from there on its status changes here.

The queue is the `experiments` table. A worker pool claims the oldest queued experiment
with one conditional UPDATE, so two pools can never both get it; from then on every
write of the pool is fenced by (worker_id, status='running'), so a pool that lost its
lease (it stopped heartbeating and another pool took over) cannot write anything more.
"""

from __future__ import annotations

import contextlib
from datetime import timedelta
from typing import Any

from sqlalchemy import ColumnElement, func, select, update
from sqlalchemy.orm import Session

from service.storage.db import changed
from service.storage.models import (
    Experiment,
    StatusEvent,
    Sweep,
    utcnow,
)
from service.storage.sequential import stop_if_answered
from service.storage.status import MOVES, Status


def moving(move: str, to: Status) -> ColumnElement[bool]:
    """The condition of `move` (status.MOVES) to `to`: the experiment is in one of its
    sources. Asking for a target the move does not have is a bug."""
    sources, targets = MOVES[move]
    assert to in targets, (move, to)
    return Experiment.status.in_(sorted(sources))


class LeaseLostError(Exception):
    """This pool no longer owns the experiment (lease expired, or it was cancelled/finished)."""


CLAIMED = "claimed"  # the reason of a claim's event: one per start or resume


def add_event(
    session: Session,
    experiment_id: int,
    status: str,
    reason: str,
    worker_id: str | None = None,
    provenance: dict[str, Any] | None = None,
) -> None:
    session.add(
        StatusEvent(
            experiment_id=experiment_id,
            status=status,
            reason=reason,
            worker_id=worker_id,
            provenance=provenance,
        )
    )


def count_queued(session: Session) -> int:
    return session.scalar(select(func.count()).where(Experiment.status == Status.QUEUED)) or 0


def claim_next(
    session: Session,
    worker_id: str,
    lease_seconds: float,
    provenance: dict[str, Any] | None = None,
) -> Experiment | None:
    """The first queued experiment, now running under `worker_id`; the claim event records
    `provenance`, what code and packages run this attempt."""
    first = (
        select(Experiment.id)
        .where(Experiment.status == Status.QUEUED)
        .order_by(Experiment.priority.desc(), Experiment.id)
        .limit(1)
        .scalar_subquery()
    )
    now = utcnow()
    claimed = session.execute(
        update(Experiment)
        .where(Experiment.id == first, moving("claim", Status.RUNNING))
        .values(
            status=Status.RUNNING,
            worker_id=worker_id,
            attempts=Experiment.attempts + 1,
            lease_expires_at=now + timedelta(seconds=lease_seconds),
            started_at=func.coalesce(Experiment.started_at, now),
        )
        .returning(Experiment.id)
    ).scalar()
    if claimed is None:
        session.rollback()
        return None
    add_event(session, claimed, Status.RUNNING, CLAIMED, worker_id, provenance)
    session.commit()
    return session.get(Experiment, claimed)


def owned(experiment_id: int, worker_id: str) -> tuple[Any, ...]:
    """The fence of every write a pool makes to a claimed experiment: its lease holds."""
    return (
        Experiment.id == experiment_id,
        Experiment.worker_id == worker_id,
        Experiment.status == Status.RUNNING,
    )


def heartbeat(
    session: Session, worker_id: str, experiment_ids: list[int], lease_seconds: float
) -> None:
    if not experiment_ids:
        return
    session.execute(
        update(Experiment)
        .where(
            Experiment.id.in_(experiment_ids),
            Experiment.worker_id == worker_id,
            Experiment.status == Status.RUNNING,
        )
        .values(lease_expires_at=utcnow() + timedelta(seconds=lease_seconds))
    )
    session.commit()


def _leave_running(
    session: Session,
    move: str,
    experiment_id: int,
    worker_id: str,
    values: dict[str, Any],
    reason: str,
) -> int | None:
    """Move the experiment out of running (not yet committed); its sweep's id."""
    sweep_id = session.execute(
        update(Experiment)
        .where(*owned(experiment_id, worker_id), moving(move, values["status"]))
        .values(lease_expires_at=None, **values)
        .returning(Experiment.sweep_id)
    ).first()
    if sweep_id is None:
        session.rollback()
        raise LeaseLostError(experiment_id)
    add_event(session, experiment_id, values["status"], reason, worker_id)
    return sweep_id[0]


def finish(
    session: Session,
    experiment_id: int,
    worker_id: str,
    status: Status,
    reason: str,
    error: str | None = None,
) -> None:
    """running -> succeeded | failed | cancelled; a success may answer its sweep's
    stopping rule, in the same transaction."""
    values = {"status": status, "finished_at": utcnow(), "error": error}
    sweep_id = _leave_running(session, "finish", experiment_id, worker_id, values, reason)
    if status == Status.SUCCEEDED and sweep_id is not None:
        stop_if_answered(session, sweep_id)
    session.commit()


def release(session: Session, experiment_id: int, worker_id: str, reason: str) -> None:
    """running -> queued (a graceful shutdown, or a fault of Ray or the database, not of the
    experiment): that claim does not count as an attempt."""
    values = {"status": Status.QUEUED, "worker_id": None, "attempts": Experiment.attempts - 1}
    _leave_running(session, "release", experiment_id, worker_id, values, reason)
    session.commit()


def release_worker(session: Session, worker_id: str, reason: str) -> list[int]:
    """Every experiment a dead worker process held goes back to the queue, attempt returned."""
    ids = list(
        session.scalars(
            select(Experiment.id).where(
                Experiment.worker_id == worker_id, Experiment.status == Status.RUNNING
            )
        )
    )
    for experiment_id in ids:
        with contextlib.suppress(LeaseLostError):  # another pool took it over meanwhile
            release(session, experiment_id, worker_id, reason)
    return ids


def set_priority(session: Session, experiment: Experiment, priority: int) -> None:
    """Takes effect at the next claim; a running experiment keeps running."""
    if experiment.priority != priority:
        experiment.priority = priority
        add_event(session, experiment.id, experiment.status, f"priority set to {priority}")
    session.commit()


def relabel(session: Session, labelled: Experiment | Sweep, labels: dict[str, Any]) -> None:
    """Set the name, tags or note given; nothing else of the experiment or sweep moves."""
    for name, value in labels.items():
        setattr(labelled, name, value)
    session.commit()


def retry(session: Session, experiment: Experiment) -> bool:
    """failed | cancelled -> queued, attempts reset: it resumes from its last checkpoint."""
    done = changed(
        session,
        update(Experiment)
        .where(Experiment.id == experiment.id, moving("retry", Status.QUEUED))
        .values(
            status=Status.QUEUED,
            attempts=0,
            error=None,
            finished_at=None,
            cancel_requested=False,
            worker_id=None,
        ),
    )
    if not done.rowcount:
        session.rollback()
        return False
    add_event(
        session, experiment.id, Status.QUEUED, "retried on request; resumes from its checkpoint"
    )
    session.commit()
    return True


def request_cancel(session: Session, experiment: Experiment) -> None:
    """Queued: cancelled at once. Running: flagged; the runner stops after its epoch."""
    if experiment.status == Status.QUEUED:
        done = changed(
            session,
            update(Experiment)
            .where(Experiment.id == experiment.id, moving("cancel", Status.CANCELLED))
            .values(status=Status.CANCELLED, finished_at=utcnow()),
        )
        if done.rowcount:
            add_event(session, experiment.id, Status.CANCELLED, "cancelled before it started")
            session.commit()
            return
        session.rollback()
        session.refresh(experiment)
    if experiment.status == Status.RUNNING and not experiment.cancel_requested:
        session.execute(
            update(Experiment)
            .where(Experiment.id == experiment.id, Experiment.status == Status.RUNNING)
            .values(cancel_requested=True)
        )
        session.commit()


def requeue_expired(session: Session, max_attempts: int) -> list[int]:
    """Running experiments whose lease ran out go back to the queue, or fail after max_attempts."""
    now = utcnow()
    expired = session.scalars(
        select(Experiment).where(
            Experiment.status == Status.RUNNING, Experiment.lease_expires_at < now
        )
    ).all()
    touched = []
    for experiment in expired:
        lost = f"lease of worker {experiment.worker_id} expired"
        if experiment.attempts >= max_attempts:
            status, reason = Status.FAILED, f"{lost}; gave up after {experiment.attempts} attempts"
            values: dict[str, Any] = {"finished_at": now, "error": reason}
        elif experiment.cancel_requested:
            status, reason, values = (
                Status.CANCELLED,
                f"{lost} while cancelling",
                {"finished_at": now},
            )
        else:
            status, reason, values = Status.QUEUED, f"{lost}; will resume from its checkpoint", {}
        done = changed(
            session,
            update(Experiment)
            .where(
                Experiment.id == experiment.id,
                moving("expire", status),
                Experiment.lease_expires_at < now,
            )
            .values(status=status, worker_id=None, lease_expires_at=None, **values),
        )
        if done.rowcount:
            add_event(session, experiment.id, status, reason)
            touched.append(experiment.id)
    session.commit()
    return touched
