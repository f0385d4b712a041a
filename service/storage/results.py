"""What a runs table reads of the experiments: their metric rows summed up per experiment
(progress, best and final meta-test success, wall time), and pages of experiments filtered
and sorted by any of those or by their own columns. Reads only; every write is in `store`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from sqlalchemy import ColumnElement, Subquery, func, select
from sqlalchemy.orm import Session, selectinload

from service.storage.models import METRIC, Experiment, MetricRow
from service.storage.status import Status


def summaries() -> Subquery:
    """One row per experiment with metric rows: the aggregates of the runs table."""
    return (
        select(
            MetricRow.experiment_id,
            func.count().label("epochs_done"),
            func.max(METRIC.env_steps).label("env_steps"),
            func.avg(METRIC.epoch_seconds).label("mean_epoch_seconds"),
            func.sum(METRIC.epoch_seconds).label("wall_seconds"),
            func.max(METRIC.test_success).label("best_test_success"),
            # Only the last epoch's row has one.
            func.max(METRIC.final_test_success).label("final_test_success"),
        )
        .group_by(MetricRow.experiment_id)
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
]


@dataclass(frozen=True)
class ExperimentFilter:
    """Which experiments a page holds: each field given must match."""

    status: Status | None = None
    task: str | None = None
    algorithm: str | None = None
    sweep: int | None = None
    owner: str | None = None

    def conditions(self) -> list[ColumnElement[bool]]:
        columns = {
            "status": Experiment.status,
            "task": Experiment.task,
            "algorithm": Experiment.algorithm,
            "sweep": Experiment.sweep_id,
            "owner": Experiment.owner,
        }
        given = {name: getattr(self, name) for name in columns}
        return [columns[n] == value for n, value in given.items() if value is not None]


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
    conditions = where.conditions()
    total = session.scalar(select(func.count()).select_from(Experiment).where(*conditions)) or 0
    table = summaries()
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
