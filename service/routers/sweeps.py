"""/sweeps: tasks x algorithms x seeds in one transaction, and their long-format CSV."""

from __future__ import annotations

import itertools
from collections import Counter
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Response, status
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from sqlalchemy import select

from core.spec import ExperimentSpec
from service import store
from service.deps import SessionDep, SettingsDep, WriteAccess
from service.models import Experiment, MetricRow, Sweep
from service.presenters import SWEEP_CSV_COLUMNS, csv_response, metric_dict, present_experiments
from service.routers.experiments import ensure_queue_room
from service.schemas import SweepIn, SweepOut, SweepSummary

router = APIRouter(prefix="/sweeps", tags=["sweeps"])

SweepId = Annotated[int, Path(ge=0, le=2**62)]
PER_RUN_FIELDS = ("task", "algorithm", "seed")


def expand(sweep: SweepIn, max_size: int) -> list[ExperimentSpec]:
    """Every combination as a validated spec; errors point at the request's fields."""
    size = len(sweep.tasks) * len(sweep.algorithms) * len(sweep.seeds)
    if size > max_size:
        raise RequestValidationError(
            [
                {
                    "loc": ("body", "tasks"),
                    "type": "too_large",
                    "msg": f"the sweep has {size} experiments; at most {max_size} are allowed",
                    "input": size,
                }
            ]
        )
    clashes = [k for k in PER_RUN_FIELDS if k in sweep.settings]
    if clashes:
        raise RequestValidationError(
            [
                {
                    "loc": ("body", "settings", k),
                    "type": "extra_forbidden",
                    "msg": f"{k!r} is set per run by the sweep's lists",
                    "input": sweep.settings[k],
                }
                for k in clashes
            ]
        )
    specs = []
    for task, algorithm, seed in itertools.product(sweep.tasks, sweep.algorithms, sweep.seeds):
        try:
            specs.append(
                ExperimentSpec(**sweep.settings, task=task, algorithm=algorithm, seed=seed)
            )
        except ValidationError as error:
            raise RequestValidationError(
                [{**e, "loc": ("body", *_sweep_loc(e["loc"]))} for e in error.errors()]
            ) from None
    return specs


def _sweep_loc(loc: tuple) -> tuple:
    field = loc[0] if loc else "settings"
    plural = {"task": "tasks", "algorithm": "algorithms", "seed": "seeds"}
    return (plural[field],) if field in plural else ("settings", *loc)


def get_sweep(session: SessionDep, sweep_id: int) -> Sweep:
    sweep = session.get(Sweep, sweep_id)
    if sweep is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sweep {sweep_id} not found")
    return sweep


def status_counts(sweep: Sweep) -> dict[str, int]:
    return dict(Counter(e.status for e in sweep.experiments))


def present_sweep(session: SessionDep, sweep: Sweep) -> SweepOut:
    experiments = present_experiments(session, list(sweep.experiments))
    return SweepOut(
        id=sweep.id,
        created_at=sweep.created_at,
        request=sweep.request,
        counts=status_counts(sweep),
        experiments=experiments,
        links={"self": f"/sweeps/{sweep.id}", "csv": f"/sweeps/{sweep.id}/metrics.csv"},
    )


@router.post(
    "", status_code=status.HTTP_201_CREATED, response_model=SweepOut, dependencies=[WriteAccess]
)
def create_sweep(body: SweepIn, session: SessionDep, settings: SettingsDep) -> SweepOut:
    specs = expand(body, settings.max_sweep_size)
    ensure_queue_room(session, settings, len(specs))
    sweep = Sweep(request=body.model_dump(mode="json"))
    session.add(sweep)
    session.flush()
    for spec in specs:
        store.new_experiment(session, spec, sweep_id=sweep.id)
    session.commit()
    session.refresh(sweep)
    return present_sweep(session, sweep)


@router.get("", response_model=list[SweepSummary])
def list_sweeps(
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=2**62)] = 0,
) -> list[SweepSummary]:
    sweeps = session.scalars(select(Sweep).order_by(Sweep.id.desc()).limit(limit).offset(offset))
    out = []
    for sweep in sweeps:
        out.append(
            SweepSummary(
                id=sweep.id,
                created_at=sweep.created_at,
                counts=status_counts(sweep),
                links={
                    "self": f"/sweeps/{sweep.id}",
                    "csv": f"/sweeps/{sweep.id}/metrics.csv",
                    "plot": f"/sweeps/{sweep.id}/plot.svg",
                    "report": f"/sweeps/{sweep.id}/report?format=html",
                },
            )
        )
    return out


@router.get("/{sweep_id}", response_model=SweepOut)
def read_sweep(sweep_id: SweepId, session: SessionDep) -> SweepOut:
    return present_sweep(session, get_sweep(session, sweep_id))


@router.get(
    "/{sweep_id}/metrics.csv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}}},
)
def read_sweep_csv(sweep_id: SweepId, session: SessionDep) -> Response:
    get_sweep(session, sweep_id)
    rows = session.execute(
        select(Experiment.id, Experiment.task, Experiment.algorithm, Experiment.seed, MetricRow)
        .join(MetricRow, MetricRow.experiment_id == Experiment.id)
        .where(Experiment.sweep_id == sweep_id)
        .order_by(Experiment.id, MetricRow.epoch)
    ).all()
    long = [
        {
            "experiment_id": eid,
            "task": task,
            "algorithm": algorithm,
            "seed": seed,
            **metric_dict(m),
        }
        for eid, task, algorithm, seed, m in rows
    ]
    return csv_response(long, f"sweep-{sweep_id}.csv", SWEEP_CSV_COLUMNS)
