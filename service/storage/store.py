"""Every state change of an experiment, as small transactions over the database.

The queue is the `experiments` table. A worker pool claims the oldest queued experiment
with one conditional UPDATE, so two pools can never both get it; from then on every
write of the pool is fenced by (worker_id, status='running'), so a pool that lost its
lease (it stopped heartbeating and another pool took over) cannot write anything more.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import secrets
from datetime import timedelta
from typing import Any, cast

import numpy as np
from sqlalchemy import CursorResult, Executable, delete, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.metrics import EpochMetrics
from core.spec import ExperimentSpec
from service.storage.models import (
    AuditEntry,
    Checkpoint,
    Experiment,
    MetricRow,
    PolicySnapshot,
    Role,
    StatusEvent,
    Sweep,
    User,
    utcnow,
)
from service.storage.status import Status


def changed(session: Session, statement: Executable) -> CursorResult[Any]:
    """Run an UPDATE; its result says how many rows it changed (`rowcount`)."""
    return cast(CursorResult[Any], session.execute(statement))


class QueueFullError(Exception):
    """Adding these experiments would take the queue over its limit."""


def ensure_queue_room(session: Session, max_queued: int, adding: int) -> None:
    if count_queued(session) + adding > max_queued:
        raise QueueFullError(f"the queue is full ({max_queued} queued experiments at most)")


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


def new_experiment(
    session: Session,
    spec: ExperimentSpec,
    sweep_id: int | None = None,
    idempotency_key: str | None = None,
    priority: int = 0,
    owner: str | None = None,
    labels: dict[str, Any] | None = None,
) -> Experiment:
    """Add a queued experiment (flushed, not committed); `labels`: its name, tags, note."""
    experiment = Experiment(
        **(labels or {}),
        owner=owner,
        priority=priority,
        task=spec.task,
        algorithm=spec.algorithm,
        seed=spec.seed,
        spec=spec.model_dump(mode="json"),
        epochs=spec.epochs,
        sweep_id=sweep_id,
        idempotency_key=idempotency_key,
    )
    session.add(experiment)
    session.flush()
    add_event(session, experiment.id, Status.QUEUED, "submitted")
    return experiment


class IdempotencyConflictError(Exception):
    """An Idempotency-Key that was used for a different experiment spec."""


def scoped_key(owner: str | None, key: str) -> str:
    """The stored form of a user's Idempotency-Key: each user has a namespace of their own,
    so one user's key never names another's experiment (a digest: a key may be 200
    characters, and so is the column). Without authentication there is one namespace."""
    if owner is None:
        return key
    return "user:" + hashlib.sha256(f"{owner}\x00{key}".encode()).hexdigest()


def _keyed(session: Session, owner: str | None, key: str) -> Experiment | None:
    """The experiment this caller's key names; a key stored before keys were scoped counts
    where it is the same user's."""
    if owner is None:
        return session.scalar(select(Experiment).where(Experiment.idempotency_key == key))
    scoped = Experiment.idempotency_key == scoped_key(owner, key)
    legacy = (Experiment.idempotency_key == key) & (Experiment.owner == owner)
    return session.scalar(select(Experiment).where(scoped | legacy))


def replayed(
    session: Session,
    spec: ExperimentSpec,
    idempotency_key: str | None,
    key_ttl: timedelta,
    owner: str | None,
) -> Experiment | None:
    """The experiment an earlier submission with this key made, if the key is live: a
    replay, answered before any quota (it adds nothing). Reusing it with another spec is
    refused; a key older than `key_ttl` is forgotten (the experiment keeps its data)."""
    if idempotency_key is None:
        return None
    existing = _keyed(session, owner, idempotency_key)
    if existing is not None and existing.created_at < utcnow() - key_ttl:
        existing.idempotency_key = None
        session.commit()
        return None
    return None if existing is None else _same_request(existing, spec, idempotency_key)


def submit(
    session: Session,
    spec: ExperimentSpec,
    idempotency_key: str | None,
    priority: int = 0,
    owner: str | None = None,
    labels: dict[str, Any] | None = None,
) -> tuple[Experiment, bool]:
    """Store one experiment under the caller's key. The caller asks `replayed` first (before
    its quota checks); a concurrent request with the same key that wins the race meanwhile
    is answered here with the experiment it made."""
    stored_key = None if idempotency_key is None else scoped_key(owner, idempotency_key)
    try:
        experiment = new_experiment(
            session, spec, idempotency_key=stored_key, priority=priority, owner=owner, labels=labels
        )
        session.commit()
    except IntegrityError:  # a concurrent request with the same key won the race
        session.rollback()
        raced = None if idempotency_key is None else _keyed(session, owner, idempotency_key)
        if raced is None or idempotency_key is None:
            raise
        return _same_request(raced, spec, idempotency_key), False
    return experiment, True


def _same_request(existing: Experiment, spec: ExperimentSpec, key: str) -> Experiment:
    # Both resolved by today's spec, so a spec stored before new fields existed still matches.
    if existing.resolved_spec != spec:
        raise IdempotencyConflictError(
            f"Idempotency-Key {key!r} was used for a different request (experiment "
            f"{existing.id}); use a new key for a new experiment"
        )
    return existing


def new_sweep(
    session: Session,
    request: dict[str, Any],
    specs: list[ExperimentSpec],
    priority: int = 0,
    owner: str | None = None,
    labels: dict[str, Any] | None = None,
) -> Sweep:
    """A sweep (with its name, tags and note) and all its queued experiments, in one
    transaction."""
    sweep = Sweep(**(labels or {}), request=request, owner=owner)
    session.add(sweep)
    session.flush()
    for spec in specs:
        new_experiment(session, spec, sweep_id=sweep.id, priority=priority, owner=owner)
    session.commit()
    session.refresh(sweep)
    return sweep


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
        .where(Experiment.id == first, Experiment.status == Status.QUEUED)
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


def _owned(experiment_id: int, worker_id: str) -> tuple[Any, ...]:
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


def record_epoch(
    session: Session,
    experiment_id: int,
    worker_id: str,
    metrics: EpochMetrics,
    lease_seconds: float,
    checkpoint: dict[str, Any] | None,
) -> bool:
    """Store one epoch's row (and a checkpoint) in one transaction; True if cancel was asked."""
    cancel = session.execute(
        update(Experiment)
        .where(*_owned(experiment_id, worker_id))
        .values(lease_expires_at=utcnow() + timedelta(seconds=lease_seconds))
        .returning(Experiment.cancel_requested)
    ).scalar()
    if cancel is None:
        session.rollback()
        raise LeaseLostError(experiment_id)
    session.add(MetricRow(experiment_id=experiment_id, **metrics.to_row()))
    if checkpoint is not None:
        session.merge(
            Checkpoint(
                experiment_id=experiment_id,
                epoch=metrics.epoch,
                state=encode_state(checkpoint),
                saved_at=utcnow(),
            )
        )
        if keeps_policy(metrics):
            theta = encode_state(checkpoint["theta"])
            session.merge(
                PolicySnapshot(experiment_id=experiment_id, epoch=metrics.epoch, theta=theta)
            )
    session.commit()
    return bool(cancel)


def keeps_policy(metrics: EpochMetrics) -> bool:
    """An epoch whose policy is kept: one that was meta-tested (its score is known)."""
    return metrics.test_success is not None or metrics.final_test_success is not None


def policy_at(session: Session, experiment_id: int, epoch: int | None) -> tuple[int, Any] | None:
    """(epoch, theta) of the latest checkpoint, or of `epoch` if its policy was kept."""
    checkpoint = session.get(Checkpoint, experiment_id)
    if checkpoint is not None and epoch in (None, checkpoint.epoch):
        return checkpoint.epoch, decode_state(checkpoint.state)["theta"]
    if epoch is None:
        return None
    snapshot = session.get(PolicySnapshot, (experiment_id, epoch))
    return None if snapshot is None else (epoch, decode_state(snapshot.theta))


def kept_policy_epochs(session: Session, experiment_id: int) -> list[int]:
    epochs = session.scalars(
        select(PolicySnapshot.epoch).where(PolicySnapshot.experiment_id == experiment_id)
    ).all()
    checkpoint = session.get(Checkpoint, experiment_id)
    return sorted(set(epochs) | ({checkpoint.epoch} if checkpoint else set()))


def _leave_running(
    session: Session, experiment_id: int, worker_id: str, values: dict[str, Any], reason: str
) -> None:
    done = changed(
        session,
        update(Experiment)
        .where(*_owned(experiment_id, worker_id))
        .values(lease_expires_at=None, **values),
    )
    if done.rowcount == 0:
        session.rollback()
        raise LeaseLostError(experiment_id)
    add_event(session, experiment_id, values["status"], reason, worker_id)
    session.commit()


def finish(
    session: Session,
    experiment_id: int,
    worker_id: str,
    status: Status,
    reason: str,
    error: str | None = None,
) -> None:
    """running -> succeeded | failed | cancelled."""
    assert status.is_final, status
    values = {"status": status, "finished_at": utcnow(), "error": error}
    _leave_running(session, experiment_id, worker_id, values, reason)


def release(session: Session, experiment_id: int, worker_id: str, reason: str) -> None:
    """running -> queued (a graceful shutdown, or a fault of Ray or the database, not of the
    experiment): that claim does not count as an attempt."""
    values = {"status": Status.QUEUED, "worker_id": None, "attempts": Experiment.attempts - 1}
    _leave_running(session, experiment_id, worker_id, values, reason)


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
        .where(
            Experiment.id == experiment.id,
            Experiment.status.in_([Status.FAILED, Status.CANCELLED]),
        )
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
            .where(Experiment.id == experiment.id, Experiment.status == Status.QUEUED)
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
                Experiment.status == Status.RUNNING,
                Experiment.lease_expires_at < now,
            )
            .values(status=status, worker_id=None, lease_expires_at=None, **values),
        )
        if done.rowcount:
            add_event(session, experiment.id, status, reason)
            touched.append(experiment.id)
    session.commit()
    return touched


def resume_point(session: Session, experiment_id: int) -> tuple[dict[str, Any] | None, int]:
    """The last checkpoint and the next epoch; rows after it are deleted (they will be re-run)."""
    checkpoint = session.get(Checkpoint, experiment_id)
    last = -1 if checkpoint is None else checkpoint.epoch
    for table in (MetricRow, PolicySnapshot):
        columns = table.__table__.c
        session.execute(
            delete(table).where(columns.experiment_id == experiment_id, columns.epoch > last)
        )
    session.commit()
    return (None if checkpoint is None else decode_state(checkpoint.state)), last + 1


def encode_state(state: dict[str, Any]) -> bytes:
    """The learner state as an .npz (no pickle): nested dicts become '/'-joined keys."""
    flat: dict[str, np.ndarray] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}{k}/", v)
        elif value is not None:
            flat[prefix.rstrip("/")] = np.asarray(value)

    walk("", state)
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **flat)
    return buffer.getvalue()


def decode_state(blob: bytes) -> dict[str, Any]:
    state: dict[str, Any] = {}
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        for key in data.files:
            *parents, leaf = key.split("/")
            node = state
            for p in parents:
                node = node.setdefault(p, {})
            node[leaf] = data[key]
    return state


# -- users, keys and the audit log -------------------------------------------------------

KEY_PREFIX = "mrl_"
# The name under which METARL_API_TOKEN acts (as an admin), and the owner migration 0007
# gave what was stored before users existed; no user may take either.
API_TOKEN_ACTOR = "api-token"
LEGACY_OWNER = "legacy"


def new_key() -> str:
    """256 random bits, URL-safe, recognisable in a leaked log by its prefix."""
    return KEY_PREFIX + secrets.token_urlsafe(32)


def key_hash(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


class UserError(ValueError):
    """A users command that cannot be done: a taken name, an unknown user."""


def has_users(session: Session) -> bool:
    """Authentication is on as soon as one user exists (revoked ones count: revoking the last
    key must not open the service)."""
    return session.scalar(select(User.id).limit(1)) is not None


def add_user(session: Session, name: str, role: Role) -> str:
    """Create a user; returns its key, which is stored nowhere but as its hash."""
    if name in (API_TOKEN_ACTOR, LEGACY_OWNER):
        raise UserError(f"{name!r} is reserved (the admin token, what predates users)")
    if session.scalar(select(User.id).where(User.name == name)) is not None:
        raise UserError(f"a user {name!r} exists already")
    key = new_key()
    session.add(User(name=name, role=role, key_hash=key_hash(key)))
    session.commit()
    return key


def _user(session: Session, name: str) -> User:
    user = session.scalar(select(User).where(User.name == name))
    if user is None:
        raise UserError(f"no user {name!r}")
    return user


def rotate_key(session: Session, name: str) -> str:
    """A new key for the user; the old one stops working at once (a revoked user is active
    again with it)."""
    user = _user(session, name)
    key = new_key()
    user.key_hash, user.key_created_at, user.revoked_at = key_hash(key), utcnow(), None
    session.commit()
    return key


def revoke_user(session: Session, name: str) -> None:
    user = _user(session, name)
    user.key_hash, user.revoked_at = None, utcnow()
    session.commit()


def user_by_key(session: Session, key: str) -> User | None:
    """The active user whose key this is. The lookup is by the key's hash, so its timing
    says nothing about the key; the hash is compared again in constant time."""
    digest = key_hash(key)
    user = session.scalar(select(User).where(User.key_hash == digest))
    if user is None or not secrets.compare_digest(user.key_hash or "", digest):
        return None
    return user


def list_users(session: Session) -> list[User]:
    return list(session.scalars(select(User).order_by(User.id)).all())


class QuotaExceededError(Exception):
    """The user has as many queued and running experiments as their quota allows."""


def ensure_user_room(session: Session, owner: str | None, quota: int | None, adding: int) -> None:
    if owner is None or quota is None:
        return
    active = session.scalar(
        select(func.count()).where(
            Experiment.owner == owner, Experiment.status.in_([Status.QUEUED, Status.RUNNING])
        )
    )
    if (active or 0) + adding > quota:
        raise QuotaExceededError(
            f"{owner} has {active} queued or running experiments; the quota is {quota} "
            f"per user (this request adds {adding})"
        )


def open_write(
    session: Session,
    actor: str | None,
    method: str,
    path: str,
    address: str | None,
    retention: tuple[int | None, float | None] = (None, None),
) -> int:
    """The audit row of a write as it arrives, before any handler, so rows are in request
    order; its answer is filled in by `close_write` (0 until then: never answered). Rows
    past the retention (the newest N, the last D days) go as new ones come."""
    entry = AuditEntry(actor=actor, method=method, path=path, status_code=0, address=address)
    session.add(entry)
    session.flush()
    max_rows, max_days = retention
    if max_rows is not None:
        session.execute(delete(AuditEntry).where(AuditEntry.id <= entry.id - max_rows))
    if max_days is not None:
        cutoff = utcnow() - timedelta(days=max_days)
        session.execute(delete(AuditEntry).where(AuditEntry.at < cutoff))
    session.commit()
    return entry.id


def close_write(session: Session, entry_id: int, status_code: int) -> None:
    session.execute(
        update(AuditEntry).where(AuditEntry.id == entry_id).values(status_code=status_code)
    )
    session.commit()


def actor_of(session: Session, key: str, api_token: str | None) -> str | None:
    """The name a valid key acts as (the audit log's actor); None for any other."""
    if api_token is not None and secrets.compare_digest(key.encode(), api_token.encode()):
        return API_TOKEN_ACTOR
    user = user_by_key(session, key)
    return None if user is None else user.name
