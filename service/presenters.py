"""Database rows to API bodies and CSV."""

from __future__ import annotations

import io
from typing import Any

from fastapi import Response
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from core.metrics import CSV_COLUMNS, write_csv
from service.models import Experiment, MetricRow, Status
from service.schemas import ExperimentOut, StatusEventOut

SWEEP_CSV_COLUMNS = ("experiment_id", "task", "algorithm", "seed", *CSV_COLUMNS)


def present_experiments(session: Session, experiments: list[Experiment]) -> list[ExperimentOut]:
    """Experiments with their progress (epochs done, env steps, ETA) in one aggregate query."""
    ids = [e.id for e in experiments]
    progress = {
        row.experiment_id: row
        for row in session.execute(
            select(
                MetricRow.experiment_id,
                func.count().label("done"),
                func.max(MetricRow.env_steps).label("steps"),
                func.avg(MetricRow.epoch_seconds).label("seconds"),
            )
            .where(MetricRow.experiment_id.in_(ids))
            .group_by(MetricRow.experiment_id)
        )
    }
    out = []
    for e in experiments:
        p = progress.get(e.id)
        done = p.done if p else 0
        eta = None
        if e.status == Status.RUNNING and p is not None:
            eta = float(p.seconds) * (e.epochs - done)
        out.append(
            ExperimentOut(
                id=e.id,
                status=e.status,
                task=e.task,
                algorithm=e.algorithm,
                seed=e.seed,
                sweep_id=e.sweep_id,
                spec=e.spec,
                epochs_done=done,
                epochs_total=e.epochs,
                env_steps=int(p.steps) if p else 0,
                created_at=e.created_at,
                started_at=e.started_at,
                finished_at=e.finished_at,
                eta_seconds=eta,
                error=e.error,
                attempts=e.attempts,
                cancel_requested=e.cancel_requested,
                history=[StatusEventOut.model_validate(ev) for ev in e.events],
                links={
                    "self": f"/experiments/{e.id}",
                    "metrics": f"/experiments/{e.id}/metrics",
                    "csv": f"/experiments/{e.id}/metrics.csv",
                    "cancel": f"/experiments/{e.id}/cancel",
                },
            )
        )
    return out


def metric_dict(row: MetricRow) -> dict[str, Any]:
    return {c: getattr(row, c) for c in CSV_COLUMNS}


def metric_dicts(rows: list[MetricRow]) -> list[dict[str, Any]]:
    return [metric_dict(r) for r in rows]


def csv_response(
    rows: list[dict[str, Any]], filename: str, columns: tuple[str, ...] = CSV_COLUMNS
) -> Response:
    buffer = io.StringIO()
    write_csv(rows, buffer, columns)
    return Response(
        buffer.getvalue(),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )
