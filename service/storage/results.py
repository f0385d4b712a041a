"""An experiment's results, written and read here: its metric rows, stored one epoch at a
time with its checkpoint (fenced by the worker's lease), and read back by epoch, by
experiment or by sweep; the runs table (each experiment's rows summed up: progress, best
and final meta-test success, wall time; pages filtered and sorted by any of those or by the
experiments' own columns); sweeps with their members and status counts."""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass, fields
from datetime import timedelta
from typing import Any, Literal, get_args

from sqlalchemy import ColumnElement, Subquery, Text, case, func, select, type_coerce, update
from sqlalchemy.orm import Session, selectinload

from core.run.metrics import EpochMetrics
from service.storage.checkpoints import encode_state, keeps_policy
from service.storage.models import (
    METRIC,
    Checkpoint,
    Experiment,
    MetricRow,
    PolicySnapshot,
    StatusEvent,
    Sweep,
    utcnow,
)
from service.storage.queue import LeaseLostError, owned
from service.storage.status import Status


def summaries() -> Subquery:
    """One row per experiment with metric rows: the aggregates of the runs table. The
    adaptation gain is the mean over the last half of the epochs done (core/analysis/adaptation.py's
    window: the last ceil(n / 2) rows) of post- minus pre-adaptation meta-train success."""
    partition = MetricRow.experiment_id
    ranked = select(
        MetricRow.experiment_id,
        METRIC.env_steps,
        METRIC.epoch_seconds,
        METRIC.test_success,
        METRIC.final_test_success,
        METRIC.policy_std,
        (METRIC.train_success_post - METRIC.train_success_pre).label("gain"),
        func.row_number().over(partition_by=partition, order_by=METRIC.epoch.desc()).label("back"),
        func.count().over(partition_by=partition).label("rows"),
    ).subquery("ranked")
    r = ranked.c
    return (
        select(
            r.experiment_id,
            func.count().label("epochs_done"),
            func.max(r.env_steps).label("env_steps"),
            func.avg(r.epoch_seconds).label("mean_epoch_seconds"),
            func.sum(r.epoch_seconds).label("wall_seconds"),
            func.max(r.test_success).label("best_test_success"),
            # Only the last epoch's row has one.
            func.max(r.final_test_success).label("final_test_success"),
            func.avg(case((2 * r.back <= r.rows + 1, r.gain))).label("adaptation_gain"),
            func.max(case((r.back == 1, r.policy_std))).label("policy_std"),
        )
        .group_by(r.experiment_id)
        .subquery("summaries")
    )


@dataclass(frozen=True)
class Summary:
    """An experiment's metric rows, summed up: all zero or None before its first epoch."""

    epochs_done: int = 0
    env_steps: int = 0
    mean_epoch_seconds: float | None = None
    wall_seconds: float = 0.0
    best_test_success: float | None = None
    final_test_success: float | None = None
    adaptation_gain: float | None = None
    policy_std: float | None = None  # the last epoch's


def summaries_of(session: Session, ids: list[int]) -> dict[int, Summary]:
    """The summary of each of these experiments, in one aggregate query."""
    table = summaries()
    found = {}
    for row in session.execute(select(table).where(table.c.experiment_id.in_(ids))):
        found[row.experiment_id] = Summary(
            epochs_done=row.epochs_done,
            env_steps=int(row.env_steps),
            mean_epoch_seconds=row.mean_epoch_seconds,
            wall_seconds=float(row.wall_seconds),
            best_test_success=row.best_test_success,
            final_test_success=row.final_test_success,
            adaptation_gain=row.adaptation_gain,
            policy_std=row.policy_std,
        )
    return {i: found.get(i, Summary()) for i in ids}


# What a page of experiments can be sorted by: its own columns and its summary's.
SortKey = Literal[
    "id",
    "created_at",
    "finished_at",
    "task",
    "algorithm",
    "seed",
    "status",
    "priority",
    "epochs_done",
    "env_steps",
    "wall_seconds",
    "best_test_success",
    "final_test_success",
    "adaptation_gain",
    "policy_std",
]


# The results a `Comparison` may test besides the spec: the sort keys the summary holds.
RESULT_FIELDS = tuple(k for k in get_args(SortKey) if k in {f.name for f in fields(Summary)})
COUNTED_FROM_ZERO = ("epochs_done", "env_steps", "wall_seconds")
OPERATORS: dict[str, Callable[[Any, Any], ColumnElement[bool]]] = {
    "=": operator.eq,
    "!=": operator.ne,
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}


@dataclass(frozen=True)
class Comparison:
    """`field op value`: a result of the runs table, or a spec field by its dotted path as
    the spec was stored (`weighting.kind`); an experiment without the field never matches."""

    field: str
    op: str
    value: str | float | bool

    def condition(self, table: Subquery) -> ColumnElement[bool]:
        compare = OPERATORS[self.op]
        if self.field in COUNTED_FROM_ZERO:  # no rows yet: 0, as the runs table shows it
            return compare(func.coalesce(table.c[self.field], 0), self.value)
        if self.field in RESULT_FIELDS:  # None before there is one: never matches
            return compare(table.c[self.field], self.value)
        stored = Experiment.spec[tuple(self.field.split("."))]
        if isinstance(self.value, bool):
            return compare(stored.as_boolean(), self.value)
        if isinstance(self.value, int | float):
            return compare(stored.as_float(), self.value)
        return compare(stored.as_string(), self.value)


@dataclass(frozen=True)
class ExperimentFilter:
    """Which experiments a page holds: each field given must match, and every comparison."""

    status: Status | None = None
    task: str | None = None
    algorithm: str | None = None
    sweep: int | None = None
    owner: str | None = None
    tag: str | None = None
    where: tuple[Comparison, ...] = ()

    def conditions(self, table: Subquery) -> list[ColumnElement[bool]]:
        """On `Experiment` outer-joined with `table`, the runs table's `summaries()`."""
        columns = {
            "status": Experiment.status,
            "task": Experiment.task,
            "algorithm": Experiment.algorithm,
            "sweep": Experiment.sweep_id,
            "owner": Experiment.owner,
        }
        given = {name: getattr(self, name) for name in columns}
        found = [columns[n] == value for n, value in given.items() if value is not None]
        if self.tag is not None:  # tags are stored ",a,b," (models.TagList)
            tags = type_coerce(Experiment.tags, Text)
            found.append(tags.contains(f",{self.tag},", autoescape=True))
        return found + [comparison.condition(table) for comparison in self.where]


def page_of_experiments(
    session: Session,
    where: ExperimentFilter,
    sort: SortKey = "id",
    descending: bool = False,
    limit: int | None = 50,
    offset: int = 0,
) -> tuple[int, list[Experiment]]:
    """(how many match, one page of them in the order asked, all with no limit); missing
    values sort last, ties by id."""
    table = summaries()
    conditions = where.conditions(table)
    joined = Experiment.__table__.outerjoin(table, table.c.experiment_id == Experiment.id)
    total = session.scalar(select(func.count()).select_from(joined).where(*conditions)) or 0
    key: Any = table.c[sort] if sort in table.c else getattr(Experiment, sort)
    ordered = key.desc() if descending else key.asc()
    tie = Experiment.id.desc() if descending else Experiment.id.asc()
    page = session.scalars(
        select(Experiment)
        .outerjoin(table, table.c.experiment_id == Experiment.id)
        .where(*conditions)
        .options(selectinload(Experiment.events))  # history without a query per row
        .order_by(key.is_(None), ordered, tie)
        .limit(limit)
        .offset(offset)
    ).all()
    return total, list(page)


def experiments_by_id(session: Session, ids: list[int]) -> list[Experiment]:
    return list(session.scalars(select(Experiment).where(Experiment.id.in_(ids))))


def sweep_members(session: Session, sweep_id: int) -> list[Experiment]:
    """A sweep's experiments, oldest first, with their histories."""
    return list(
        session.scalars(
            select(Experiment)
            .where(Experiment.sweep_id == sweep_id)
            .options(selectinload(Experiment.events))
            .order_by(Experiment.id)
        )
    )


def page_of_sweeps(session: Session, limit: int, offset: int) -> list[Sweep]:
    """Newest first."""
    return list(
        session.scalars(select(Sweep).order_by(Sweep.id.desc()).limit(limit).offset(offset))
    )


def sweep_status_counts(session: Session, sweep_ids: list[int]) -> dict[int, dict[str, int]]:
    """Each sweep's experiments counted by status, in one GROUP BY (no query per sweep)."""
    counts: dict[int, dict[str, int]] = {i: {} for i in sweep_ids}
    for sweep_id, status, n in session.execute(
        select(Experiment.sweep_id, Experiment.status, func.count())
        .where(Experiment.sweep_id.in_(sweep_ids))
        .group_by(Experiment.sweep_id, Experiment.status)
    ):
        counts[sweep_id][status] = n  # type: ignore[index]  # filtered to these sweeps
    return counts


def status_counts(session: Session) -> dict[str, int]:
    """Every experiment counted by status."""
    query = select(Experiment.status, func.count()).group_by(Experiment.status)
    return {status: n for status, n in session.execute(query)}


def metric_rows(session: Session, experiment_id: int, after: int | None = None) -> list[MetricRow]:
    """An experiment's rows by epoch, those after epoch `after` where given."""
    query = select(MetricRow).where(MetricRow.experiment_id == experiment_id)
    if after is not None:
        query = query.where(METRIC.epoch > after)
    return list(session.scalars(query.order_by(METRIC.epoch)))


def metric_rows_of(session: Session, ids: list[int]) -> dict[int, list[MetricRow]]:
    """The rows of each of these experiments by epoch, in one query."""
    rows: dict[int, list[MetricRow]] = {i: [] for i in ids}
    query = (
        select(MetricRow)
        .where(MetricRow.experiment_id.in_(ids))
        .order_by(MetricRow.experiment_id, METRIC.epoch)
    )
    for row in session.scalars(query):
        rows[row.experiment_id].append(row)
    return rows


def sweep_rows(session: Session, sweep_id: int) -> list[tuple[Experiment, MetricRow]]:
    """Every metric row of a sweep's experiments, with its experiment: by experiment, then
    epoch (the sweep's long-format CSV)."""
    query = (
        select(Experiment, MetricRow)
        .join(MetricRow, MetricRow.experiment_id == Experiment.id)
        .where(Experiment.sweep_id == sweep_id)
        .order_by(Experiment.id, METRIC.epoch)
    )
    return [(e, m) for e, m in session.execute(query)]


def version_of(session: Session, experiment_id: int) -> tuple[int, int | None, int]:
    """(rows, the newest row's id, events) of an experiment: what changes when it does."""
    rows, last_row = session.execute(
        select(func.count(), func.max(MetricRow.id)).where(MetricRow.experiment_id == experiment_id)
    ).one()
    events = session.scalar(select(func.count()).where(StatusEvent.experiment_id == experiment_id))
    return rows, last_row, events or 0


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
        .where(*owned(experiment_id, worker_id))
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
