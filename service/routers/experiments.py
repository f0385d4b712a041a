"""/experiments: submit, list, inspect, metrics (JSON and CSV), cancel."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Header, HTTPException, Path, Query, Response, status
from sqlalchemy import func, select

from core.metrics import EpochMetrics
from core.spec import ExperimentSpec
from service import store
from service.deps import SessionDep, SettingsDep, WriteAccess
from service.models import Experiment, MetricRow, Status
from service.presenters import csv_response, metric_dicts, present_experiments
from service.schemas import ExperimentOut, ExperimentPage

router = APIRouter(prefix="/experiments", tags=["experiments"])

ExperimentId = Annotated[int, Path(ge=0, le=2**62)]


def get_experiment(session: SessionDep, experiment_id: int) -> Experiment:
    experiment = session.get(Experiment, experiment_id)
    if experiment is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"experiment {experiment_id} not found")
    return experiment


def ensure_queue_room(session: SessionDep, settings: SettingsDep, adding: int) -> None:
    if store.count_queued(session) + adding > settings.max_queued:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"the queue is full ({settings.max_queued} queued experiments at most)",
        )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=ExperimentOut,
    dependencies=[WriteAccess],
    responses={200: {"description": "an earlier submission with this Idempotency-Key"}},
)
def submit_experiment(
    spec: ExperimentSpec,
    session: SessionDep,
    settings: SettingsDep,
    response: Response,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
) -> ExperimentOut:
    ensure_queue_room(session, settings, 1)
    experiment, created = store.submit(session, spec, idempotency_key)
    if not created:
        response.status_code = status.HTTP_200_OK
    return present_experiments(session, [experiment])[0]


@router.get("", response_model=ExperimentPage)
def list_experiments(
    session: SessionDep,
    status_: Annotated[Status | None, Query(alias="status")] = None,
    task: Annotated[str | None, Query(max_length=64)] = None,
    algorithm: Annotated[str | None, Query(max_length=32)] = None,
    sweep: Annotated[int | None, Query(ge=1, le=2**62)] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=2**62)] = 0,
) -> ExperimentPage:
    conditions: list[Any] = []
    if status_ is not None:
        conditions.append(Experiment.status == status_)
    if task is not None:
        conditions.append(Experiment.task == task)
    if algorithm is not None:
        conditions.append(Experiment.algorithm == algorithm)
    if sweep is not None:
        conditions.append(Experiment.sweep_id == sweep)
    total = session.scalar(select(func.count()).select_from(Experiment).where(*conditions)) or 0
    page = session.scalars(
        select(Experiment).where(*conditions).order_by(Experiment.id).limit(limit).offset(offset)
    ).all()
    return ExperimentPage(
        items=present_experiments(session, list(page)), total=total, limit=limit, offset=offset
    )


@router.get("/{experiment_id}", response_model=ExperimentOut)
def read_experiment(experiment_id: ExperimentId, session: SessionDep) -> ExperimentOut:
    return present_experiments(session, [get_experiment(session, experiment_id)])[0]


def metric_rows(session: SessionDep, experiment_id: int, after: int | None) -> list[MetricRow]:
    get_experiment(session, experiment_id)
    query = select(MetricRow).where(MetricRow.experiment_id == experiment_id)
    if after is not None:
        query = query.where(MetricRow.epoch > after)
    return list(session.scalars(query.order_by(MetricRow.epoch)).all())


After = Annotated[int | None, Query(ge=-1, le=10**9, description="only epochs after this one")]


@router.get("/{experiment_id}/metrics", response_model=list[EpochMetrics])
def read_metrics(
    experiment_id: ExperimentId, session: SessionDep, after: After = None
) -> list[dict[str, Any]]:
    return metric_dicts(metric_rows(session, experiment_id, after))


@router.get(
    "/{experiment_id}/metrics.csv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}}},
)
def read_metrics_csv(
    experiment_id: ExperimentId, session: SessionDep, after: After = None
) -> Response:
    rows = metric_dicts(metric_rows(session, experiment_id, after))
    return csv_response(rows, f"experiment-{experiment_id}.csv")


@router.post("/{experiment_id}/cancel", response_model=ExperimentOut, dependencies=[WriteAccess])
def cancel_experiment(experiment_id: ExperimentId, session: SessionDep) -> ExperimentOut:
    experiment = get_experiment(session, experiment_id)
    if Status(experiment.status).is_final:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"experiment {experiment_id} is already {experiment.status}"
        )
    store.request_cancel(session, experiment)
    session.refresh(experiment)
    return present_experiments(session, [experiment])[0]
