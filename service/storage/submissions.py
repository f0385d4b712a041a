"""New experiments and sweeps, queued: what a submission writes.

An experiment enters the queue here and only here, with its `submitted` event, in the
status `queued`; from then on its status changes in `queue.py`. A submission's
Idempotency-Key names one experiment per user: a replay gets that experiment back, the
same key with another spec is refused, and two concurrent requests with one key make one
experiment (the unique index decides the race).
"""

from __future__ import annotations

import hashlib
from datetime import timedelta
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.specs.model import ExperimentSpec
from core.specs.upgrade import stamped
from service.settings import Settings
from service.storage.db import changed
from service.storage.models import AdmissionLock, Experiment, Sweep, utcnow
from service.storage.queue import add_event, count_queued
from service.storage.status import Status
from service.storage.users import ensure_user_room


class QueueFullError(Exception):
    """Adding these experiments would take the queue over its limit."""


def admit(session: Session, settings: Settings, owner: str | None, adding: int) -> None:
    """Room for `adding` more queued experiments of `owner`, within `max_queued` and the
    user's quota, checked under the admission lock. The lock is held until the caller
    commits the experiments it admitted (or rolls back), so concurrent requests are checked
    one after the other against what the earlier ones stored. Refused: rolled back, so the
    lock goes with the refusal."""
    taken = changed(
        session,
        update(AdmissionLock)
        .where(AdmissionLock.id == 1)
        .values(admissions=AdmissionLock.admissions + 1),
    )
    if taken.rowcount != 1:
        raise RuntimeError("the admission_lock row is missing: run the migrations (0010)")
    try:
        if count_queued(session) + adding > settings.max_queued:
            raise QueueFullError(
                f"the queue is full ({settings.max_queued} queued experiments at most)"
            )
        ensure_user_room(session, owner, settings.user_quota, adding)
    except Exception:
        session.rollback()
        raise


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
        arm=spec.arm,
        seed=spec.seed,
        spec=stamped(spec.model_dump(mode="json")),
        epochs=spec.epochs,
        sweep_id=sweep_id,
        idempotency_key=idempotency_key,
    )
    session.add(experiment)
    session.flush()
    add_event(session, experiment.id, Status.QUEUED, "submitted")
    return experiment


def fill_arms(session: Session) -> int:
    """Give each experiment stored before arms were (schema 0013) its arm, from its spec;
    one that today's spec refuses keeps its algorithm's name. How many were filled."""
    missing = list(session.scalars(select(Experiment).where(Experiment.arm.is_(None))))
    for experiment in missing:
        try:
            experiment.arm = experiment.resolved_spec.arm
        except ValueError:
            experiment.arm = experiment.algorithm
    session.commit()
    return len(missing)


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
    design: dict[str, Any] | None = None,
) -> Sweep:
    """A sweep (with its name, tags and note, and a sequential one's design) and all its
    queued experiments, in one transaction."""
    sweep = Sweep(**(labels or {}), request=request, owner=owner, design=design)
    session.add(sweep)
    session.flush()
    for spec in specs:
        new_experiment(session, spec, sweep_id=sweep.id, priority=priority, owner=owner)
    session.commit()
    session.refresh(sweep)
    return sweep
