"""Database tables: experiments, sweeps, their status history, metrics and checkpoints; the
users who own them and the audit log of every write."""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeEngine

from core.run.metrics import CSV_COLUMNS, column_type
from core.specs.model import ExperimentSpec
from service.storage.status import Status


class Role(StrEnum):
    """What a user's key may do: read reads; submit also submits and changes its own
    experiments and sweeps; admin changes anyone's and manages users."""

    READ = "read"
    SUBMIT = "submit"
    ADMIN = "admin"

    def allows(self, needed: Role) -> bool:
        order = list(Role)
        return order.index(self) >= order.index(needed)


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """Stored as naive UTC (SQLite has no time zones), returned time-zone aware."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: object) -> datetime | None:
        return None if value is None else value.astimezone(UTC).replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect: object) -> datetime | None:
        return None if value is None else value.replace(tzinfo=UTC)


class TagList(TypeDecorator[list[str]]):
    """A list of tags, stored as text ",a,b," (NULL for none): a tag is found with LIKE
    '%,a,%' on every database (`tagged`)."""

    impl = Text
    cache_ok = True

    def process_bind_param(self, value: list[str] | None, dialect: object) -> str | None:
        return "," + ",".join(value) + "," if value else None

    def process_result_value(self, value: str | None, dialect: object) -> list[str]:
        return [tag for tag in (value or "").split(",") if tag]


class Labelled:
    """A person's words on an experiment or a sweep, changeable at any time; nothing that
    computes reads them."""

    name: Mapped[str | None] = mapped_column(String(200))
    tags: Mapped[list[str]] = mapped_column(TagList, default=list, nullable=True)  # NULL: none
    note: Mapped[str | None] = mapped_column(Text)


# Vectors of a metric row (weights, signals, task indices) as JSON lists; missing as SQL NULL.
Vector = JSON(none_as_null=True)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar = {datetime: UTCDateTime}


class Sweep(Labelled, Base):
    __tablename__ = "sweeps"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    # The user who submitted it; None where no user existed (authentication off).
    owner: Mapped[str | None] = mapped_column(String(64), index=True)
    # A sequential sweep's design (`core.analysis.sequential.Design`: looks and bounds,
    # computed once when it was created), and the answer that stopped it: None while it goes on.
    design: Mapped[dict[str, Any] | None] = mapped_column(JSON(none_as_null=True))
    verdict: Mapped[str | None] = mapped_column(String(16))
    verdict_pairs: Mapped[int | None] = mapped_column(Integer)
    decided_at: Mapped[datetime | None] = mapped_column()
    experiments: Mapped[list[Experiment]] = relationship(back_populates="sweep")


class Experiment(Labelled, Base):
    __tablename__ = "experiments"
    __table_args__ = (
        Index("ix_experiments_status_id", "status", "id"),
        CheckConstraint(
            "status IN (" + ", ".join(f"'{s.value}'" for s in Status) + ")",
            name="ck_experiments_status",
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    sweep_id: Mapped[int | None] = mapped_column(ForeignKey("sweeps.id"), index=True)
    idempotency_key: Mapped[str | None] = mapped_column(String(200), unique=True)
    task: Mapped[str] = mapped_column(String(64), index=True)
    algorithm: Mapped[str] = mapped_column(String(32), index=True)
    # ExperimentSpec.arm, at submission; NULL only until start-up fills a row of before 0013.
    arm: Mapped[str] = mapped_column(String(200), nullable=True)
    seed: Mapped[int] = mapped_column(Integer)
    owner: Mapped[str | None] = mapped_column(String(64), index=True)  # as the sweep's
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    epochs: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16), default=Status.QUEUED)
    # The queue is served highest priority first, then in submission order.
    priority: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    cancel_requested: Mapped[bool] = mapped_column(default=False)
    error: Mapped[str | None] = mapped_column(Text)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    worker_id: Mapped[str | None] = mapped_column(String(100))
    lease_expires_at: Mapped[datetime | None] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column()
    finished_at: Mapped[datetime | None] = mapped_column()

    sweep: Mapped[Sweep | None] = relationship(back_populates="experiments")
    events: Mapped[list[StatusEvent]] = relationship(
        back_populates="experiment", order_by="StatusEvent.id"
    )

    @property
    def resolved_spec(self) -> ExperimentSpec:
        """The stored spec as today's ExperimentSpec reads it, through the upgrader's steps
        (`ExperimentSpec.from_stored`): the one place a stored spec becomes a spec again."""
        return ExperimentSpec.from_stored(self.spec)


class StatusEvent(Base):
    __tablename__ = "status_events"

    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), index=True)
    at: Mapped[datetime] = mapped_column(default=utcnow)
    status: Mapped[str] = mapped_column(String(16))
    reason: Mapped[str] = mapped_column(Text)
    worker_id: Mapped[str | None] = mapped_column(String(100))
    # A claim's: the code and packages of the pool that ran this attempt (`provenance()`).
    provenance: Mapped[dict[str, Any] | None] = mapped_column(JSON(none_as_null=True))

    experiment: Mapped[Experiment] = relationship(back_populates="events")


def epoch_metric_columns() -> dict[str, Any]:
    """One column per field of `core.run.metrics.EpochMetrics`, of its type and nullability:
    adding a metric there adds it here (and a migration says so)."""
    sql_type: dict[type, TypeEngine[Any] | type[TypeEngine[Any]]] = {
        int: Integer,
        float: Float,
        tuple: Vector,
    }
    columns = {}
    for name in CSV_COLUMNS:
        kind, optional = column_type(name)
        columns[name] = mapped_column(sql_type[kind], nullable=optional)
    return columns


class MetricRow(Base):
    """One epoch of one experiment: the columns of `core.run.metrics.EpochMetrics`."""

    __tablename__ = "metrics"
    __table_args__ = (UniqueConstraint("experiment_id", "epoch"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"))
    locals().update(epoch_metric_columns())  # epoch, env_steps, ... final_test_success_by_class
    recorded_at: Mapped[datetime] = mapped_column(default=utcnow)


# The generated columns by name, for queries a type checker can follow: METRIC.epoch.
METRIC = MetricRow.__table__.c


class Checkpoint(Base):
    """The learner state after `epoch`, written in the same transaction as that epoch's row."""

    __tablename__ = "checkpoints"

    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), primary_key=True)
    epoch: Mapped[int] = mapped_column(Integer)
    state: Mapped[bytes] = mapped_column(LargeBinary)
    saved_at: Mapped[datetime] = mapped_column(default=utcnow)


class PolicySnapshot(Base):
    """theta after an epoch that was meta-tested: what `/policy?epoch=` serves besides the
    latest checkpoint (written in the same transaction as that epoch's row)."""

    __tablename__ = "policy_snapshots"

    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), primary_key=True)
    epoch: Mapped[int] = mapped_column(Integer, primary_key=True)
    theta: Mapped[bytes] = mapped_column(LargeBinary)


class User(Base):
    """A person (or a program) with a key. Only the key's SHA-256 is stored: keys are 256
    random bits, so a fast hash is as good as a slow one and a lookup by it needs no scan."""

    __tablename__ = "users"
    __table_args__ = (
        CheckConstraint(
            "role IN (" + ", ".join(f"'{r.value}'" for r in Role) + ")", name="ck_users_role"
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    key_hash: Mapped[str | None] = mapped_column(String(64), unique=True)  # None: revoked
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    key_created_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column()


class AuditEntry(Base):
    """One write request, allowed or refused: who, what, when, from where, and the answer."""

    __tablename__ = "audit_log"

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    actor: Mapped[str | None] = mapped_column(String(64), index=True)  # None: no valid key
    method: Mapped[str] = mapped_column(String(8))
    path: Mapped[str] = mapped_column(Text)
    status_code: Mapped[int] = mapped_column(Integer)
    address: Mapped[str | None] = mapped_column(String(64))


class AdmissionLock(Base):
    """One row that every admission (a submission, a sweep, a retry) updates first: the
    update locks it (a row lock on PostgreSQL, the write lock on SQLite) until the
    admission commits, so the quota and queue checks and the insert they allow are one
    step, never two that concurrent requests can interleave."""

    __tablename__ = "admission_lock"

    id: Mapped[int] = mapped_column(primary_key=True)
    admissions: Mapped[int] = mapped_column(Integer)  # how many took it: a count, never read
