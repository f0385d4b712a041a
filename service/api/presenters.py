"""Database rows to API bodies and CSV."""

from __future__ import annotations

import io
import json
from collections import Counter
from typing import Any

from fastapi import Response
from sqlalchemy.orm import Session

from core.analysis.paired import Spread, spread
from core.analysis.sequential import Verdict, in_words
from core.envs.tasks import n_tasks, set_classes
from core.numbers import finite_or_none
from core.run.metrics import CSV_COLUMNS, write_csv
from core.specs.upgrade import upgrade
from service.api.filters import GROUP_FIELDS
from service.api.links import Links
from service.api.schemas import (
    ExperimentGroup,
    ExperimentOut,
    LabelsOut,
    LookOut,
    SequentialOut,
    StatusEventOut,
    SweepOut,
    SweepSummary,
)
from service.storage import queue
from service.storage.models import Experiment, MetricRow, Sweep
from service.storage.results import summaries_of, sweep_members, sweep_status_counts
from service.storage.sequential import SequentialState, sequential_state
from service.storage.status import Status

SWEEP_CSV_COLUMNS = ("experiment_id", "owner", "task", "algorithm", "seed", *CSV_COLUMNS)


def labels_of(labelled: Experiment | Sweep) -> dict[str, Any]:
    """Its name, tags and note: the fields of `LabelsOut`."""
    return {name: getattr(labelled, name) for name in LabelsOut.model_fields}


def present_experiments(
    session: Session, links: Links, experiments: list[Experiment]
) -> list[ExperimentOut]:
    """Experiments with their progress and results (epochs done, env steps, ETA, best and
    final meta-test success, adaptation gain, final sigma), summed up in one aggregate
    query."""
    summaries = summaries_of(session, [e.id for e in experiments])
    out = []
    for e in experiments:
        summary = summaries[e.id]
        eta = None
        if e.status == Status.RUNNING and summary.mean_epoch_seconds is not None:
            eta = summary.mean_epoch_seconds * (e.epochs - summary.epochs_done)
        out.append(
            ExperimentOut(
                id=e.id,
                **labels_of(e),
                status=e.status,
                task=e.task,
                algorithm=e.algorithm,
                arm=e.arm,
                seed=e.seed,
                owner=e.owner,
                sweep_id=e.sweep_id,
                spec=upgrade(e.spec),  # any release's, in today's shape
                epochs_done=summary.epochs_done,
                epochs_total=e.epochs,
                env_steps=summary.env_steps,
                wall_seconds=summary.wall_seconds,
                best_test_success=summary.best_test_success,
                final_test_success=summary.final_test_success,
                adaptation_gain=summary.adaptation_gain,
                policy_std=summary.policy_std,
                created_at=e.created_at,
                started_at=e.started_at,
                finished_at=e.finished_at,
                eta_seconds=eta,
                error=e.error,
                priority=e.priority,
                attempts=e.attempts,
                claims=sum(ev.reason == queue.CLAIMED for ev in e.events),
                cancel_requested=e.cancel_requested,
                history=[StatusEventOut.model_validate(ev) for ev in e.events],
                links=links.experiment(e.id),
                classes={split: list(set_classes(e.task, split)) for split in ("train", "test")},
                held_out_goals=n_tasks(e.task, "test"),
            )
        )
    return out


def group_key(experiment: ExperimentOut, fields: list[str]) -> dict[str, Any]:
    """The experiment's value of each grouping field: its own, else its resolved spec's."""
    own = experiment.model_dump(include=set(GROUP_FIELDS))
    return {f: own[f] if f in GROUP_FIELDS else spec_value(experiment.spec, f) for f in fields}


def spec_value(spec: dict[str, Any], path: str) -> Any:
    """A spec field's value, a sub-object's by its dotted path (weighting.kind); None where
    the spec has no such field (a weighting knob of another kind)."""
    value: Any = spec
    for name in path.split("."):
        value = value.get(name) if isinstance(value, dict) else None
    return value


def group_experiments(experiments: list[ExperimentOut], fields: list[str]) -> list[ExperimentGroup]:
    """The experiments grouped by `fields`, in the order of each group's first experiment."""
    groups: dict[str, list[ExperimentOut]] = {}
    for e in experiments:
        groups.setdefault(json.dumps(group_key(e, fields), sort_keys=True), []).append(e)

    def of(members: list[ExperimentOut], column: str) -> Spread:
        return spread(getattr(m, column) for m in members)

    return [
        ExperimentGroup(
            key=group_key(members[0], fields),
            ids=[m.id for m in members],
            sweeps=sorted({m.sweep_id for m in members if m.sweep_id is not None}),
            final_test_success=of(members, "final_test_success"),
            best_test_success=of(members, "best_test_success"),
            wall_seconds=of(members, "wall_seconds"),
        )
        for members in groups.values()
    ]


def present_sequential(session: Session, sweep: Sweep) -> SequentialOut | None:
    state = sequential_state(session, sweep)
    return None if state is None else sequential_out(state)


def sequential_out(state: SequentialState) -> SequentialOut:
    return SequentialOut(
        rule=state.rule,
        state="running" if state.verdict == Verdict.GO_ON else "stopped",
        verdict=state.verdict,
        summary=in_words(state.rule.pair, state.design, state.looks),
        planned_looks=list(state.design.looks),
        bounds=[finite_or_none(b) for b in state.design.bounds],
        looks=[
            LookOut(
                pairs=k.pairs,
                mean=k.mean,
                sd=k.sd,
                low=finite_or_none(k.low),
                high=finite_or_none(k.high),
                bound=finite_or_none(k.bound),
                verdict=k.verdict,
            )
            for k in state.looks
        ],
        differences=state.differences,
        waiting_for=state.waiting_for,
    )


def summarise_sweeps(session: Session, links: Links, sweeps: list[Sweep]) -> list[SweepSummary]:
    """Sweeps with their status counts, in one GROUP BY (no query per sweep)."""
    counts = sweep_status_counts(session, [s.id for s in sweeps])
    return [
        SweepSummary(
            id=s.id,
            **labels_of(s),
            owner=s.owner,
            created_at=s.created_at,
            counts=counts[s.id],
            links=links.sweep(s.id),
            request=s.request,
            sequential=present_sequential(session, s),
        )
        for s in sweeps
    ]


def present_sweep(session: Session, links: Links, sweep: Sweep) -> SweepOut:
    experiments = sweep_members(session, sweep.id)
    return SweepOut(
        id=sweep.id,
        **labels_of(sweep),
        owner=sweep.owner,
        created_at=sweep.created_at,
        counts=dict(Counter(e.status for e in experiments)),
        links=links.sweep(sweep.id),
        request=sweep.request,
        sequential=present_sequential(session, sweep),
        experiments=present_experiments(session, links, experiments),
    )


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
