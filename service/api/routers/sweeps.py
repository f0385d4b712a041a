"""/sweeps: tasks x algorithms x seeds in one transaction (or a sequential comparison),
their long-format CSV, and cancelling a whole sweep."""

from __future__ import annotations

import itertools
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError

from core.specs.model import SWEEP_LISTS, ExperimentSpec
from service.api.deps import (
    ChangeableSweep,
    LinksDep,
    ReadAccess,
    SessionDep,
    SettingsDep,
    Submitter,
    SweepDep,
    allowed_priority,
)
from service.api.presenters import (
    SWEEP_CSV_COLUMNS,
    csv_response,
    metric_dict,
    present_sweep,
    summarise_sweeps,
)
from service.api.schemas import (
    Labels,
    LabelsPatch,
    SweepIn,
    SweepOut,
    SweepSummary,
    error_responses,
)
from service.storage import queue, submissions
from service.storage.results import page_of_sweeps, sweep_rows
from service.storage.sequential import cancel_members, stored_design

router = APIRouter(
    prefix="/sweeps",
    tags=["sweeps"],
    dependencies=[ReadAccess],
    responses=error_responses(400, 401, 403, 404, 413, 429),
)


Problem = tuple[tuple[str | int, ...], str, object]  # where in the body, why, what was given


def refused(*problems: Problem, kind: str = "value_error") -> RequestValidationError:
    """A 422 naming each problem's field."""
    return RequestValidationError(
        [
            {"loc": ("body", *loc), "type": kind, "msg": msg, "input": given}
            for loc, msg, given in problems
        ]
    )


def runs_of(sweep: SweepIn) -> list[tuple[str, str, int]]:
    """(task, algorithm, seed) of every run. A sequential sweep's seed by seed, both arms of
    a seed before the next, up to its largest number of pairs: the queue's order."""
    rule = sweep.stopping_rule
    if rule is None:
        return list(itertools.product(sweep.tasks, sweep.algorithms, sweep.seeds))
    pairs = rule.max_pairs or len(sweep.seeds)
    return [(sweep.tasks[0], arm, seed) for seed in sweep.seeds[:pairs] for arm in rule.arms]


def refuse_unfit_rule(sweep: SweepIn) -> None:
    """The stopping rule against the sweep's lists (what spec_rules.stopping_rule_fits states
    in the schema): one task, its arms the sweep's two algorithms, a final meta-test, and
    at least max_pairs seeds."""
    rule = sweep.stopping_rule
    if rule is None:
        return
    problems: list[Problem] = []
    if len(sweep.tasks) != 1:
        problems.append((("tasks",), "a sweep with a stopping rule runs one task", sweep.tasks))
    unknown = [arm for arm in rule.arms if arm not in sweep.algorithms]
    if unknown:
        msg = f"arm {unknown[0]!r} is not one of the sweep's algorithms {sweep.algorithms}"
        problems.append((("stopping_rule", "arms"), msg, rule.arms))
    elif len(sweep.algorithms) != 2:
        msg = "a sweep with a stopping rule runs its two arms and nothing else"
        problems.append((("algorithms",), msg, sweep.algorithms))
    if len(sweep.seeds) < 2:
        problems.append((("seeds",), "a stopping rule needs at least 2 seeds", sweep.seeds))
    if rule.max_pairs is not None and rule.max_pairs > len(sweep.seeds):
        msg = f"{rule.max_pairs} pairs need as many seeds; the sweep lists {len(sweep.seeds)}"
        problems.append((("stopping_rule", "max_pairs"), msg, rule.max_pairs))
    if sweep.settings.get("final_test_tasks") == 0:
        msg = "the stopping rule scores each run by its final meta-test: at least 1 task"
        problems.append((("settings", "final_test_tasks"), msg, 0))
    if problems:
        raise refused(*problems)


def expand(sweep: SweepIn, max_size: int) -> list[ExperimentSpec]:
    """Every run as a validated spec; errors point at the request's fields."""
    refuse_unfit_rule(sweep)
    runs = runs_of(sweep)
    if (size := len(runs)) > max_size:
        msg = f"the sweep has {size} experiments; at most {max_size} are allowed"
        raise refused((("tasks",), msg, size), kind="too_large")
    clashes = [k for k in SWEEP_LISTS if k in sweep.settings]
    if clashes:
        raise refused(
            *(
                (("settings", k), f"{k!r} is set per run by the sweep's lists", sweep.settings[k])
                for k in clashes
            ),
            kind="extra_forbidden",
        )
    specs = []
    for task, algorithm, seed in runs:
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
    return (SWEEP_LISTS[field],) if field in SWEEP_LISTS else ("settings", *loc)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=SweepOut)
def create_sweep(
    body: SweepIn, session: SessionDep, links: LinksDep, settings: SettingsDep, caller: Submitter
) -> SweepOut:
    allowed_priority(caller, settings, body.priority)
    specs = expand(body, settings.max_sweep_size)
    submissions.admit(session, settings, caller.owner, len(specs))
    unsaid = set(Labels.model_fields) | ({"stopping_rule"} if body.stopping_rule is None else set())
    request = body.model_dump(mode="json", exclude=unsaid)
    rule = body.stopping_rule
    design = None if rule is None else stored_design(rule.design(len(body.seeds)))
    sweep = submissions.new_sweep(
        session, request, specs, body.priority, caller.owner, body.given(), design
    )
    return present_sweep(session, links, sweep)


@router.patch("/{sweep_id}", response_model=SweepOut)
def update_sweep(
    sweep: ChangeableSweep, changes: LabelsPatch, session: SessionDep, links: LinksDep
) -> SweepOut:
    """Change the sweep's name, tags or note; a field left out stays as it is."""
    queue.relabel(session, sweep, changes.given())
    session.refresh(sweep)
    return present_sweep(session, links, sweep)


@router.post(
    "/{sweep_id}/cancel",
    response_model=SweepOut,
    responses={409: {"description": "every run of the sweep has finished"}},
)
def cancel_sweep(sweep: ChangeableSweep, session: SessionDep, links: LinksDep) -> SweepOut:
    """Cancel every queued run of the sweep at once and ask its running ones to stop after
    their epoch; its finished runs stay (each can be retried)."""
    if not cancel_members(session, sweep.id, f"sweep {sweep.id} cancelled on request"):
        session.rollback()
        raise HTTPException(status.HTTP_409_CONFLICT, f"every run of sweep {sweep.id} has finished")
    session.commit()
    session.refresh(sweep)
    return present_sweep(session, links, sweep)


@router.get("", response_model=list[SweepSummary])
def list_sweeps(
    session: SessionDep,
    links: LinksDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=2**62)] = 0,
) -> list[SweepSummary]:
    return summarise_sweeps(session, links, page_of_sweeps(session, limit, offset))


@router.get("/{sweep_id}", response_model=SweepOut)
def read_sweep(sweep: SweepDep, session: SessionDep, links: LinksDep) -> SweepOut:
    return present_sweep(session, links, sweep)


@router.get(
    "/{sweep_id}/metrics.csv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}}},
)
def read_sweep_csv(sweep: SweepDep, session: SessionDep) -> Response:
    long = [
        {
            "experiment_id": e.id,
            "owner": e.owner,
            "task": e.task,
            "algorithm": e.algorithm,
            "seed": e.seed,
            **metric_dict(m),
        }
        for e, m in sweep_rows(session, sweep.id)
    ]
    return csv_response(long, f"sweep-{sweep.id}.csv", SWEEP_CSV_COLUMNS)
