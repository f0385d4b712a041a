"""/experiments: submit, list, inspect, metrics (JSON and CSV), reprioritise, cancel, retry."""

from __future__ import annotations

from datetime import timedelta
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request, Response, status
from fastapi.exceptions import RequestValidationError

from core.run.metrics import EpochMetrics
from core.specs.model import ExperimentSpec
from service.api.deps import (
    CallerDep,
    ChangeableExperiment,
    ExperimentDep,
    LinksDep,
    ReadAccess,
    SessionDep,
    SettingsDep,
    Submitter,
    allowed_priority,
)
from service.api.filters import (
    GROUP_FIELDS,
    SPEC_GROUP_FIELDS,
    WHERE_HELP,
    GroupField,
    WhereTerm,
    comparison,
)
from service.api.presenters import (
    csv_response,
    group_experiments,
    metric_dicts,
    present_experiments,
)
from service.api.schemas import (
    NAME_HELP,
    NOTE_HELP,
    TAGS_HELP,
    ExperimentGroup,
    ExperimentOut,
    ExperimentPage,
    ExperimentPatch,
    Labels,
    Tag,
    error_responses,
)
from service.storage import queue, submissions
from service.storage.models import Experiment
from service.storage.results import (
    ExperimentFilter,
    SortKey,
    metric_rows,
    page_of_experiments,
    version_of,
)
from service.storage.status import PRIORITY_HELP, PRIORITY_RANGE, Status

router = APIRouter(
    prefix="/experiments",
    tags=["experiments"],
    dependencies=[ReadAccess],
    responses=error_responses(400, 401, 403, 404, 409, 413, 429),
)


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=ExperimentOut,
    responses={
        200: {"description": "an earlier submission with this Idempotency-Key"},
        409: {"description": "the Idempotency-Key was used for a different spec"},
    },
)
def submit_experiment(
    spec: ExperimentSpec,
    session: SessionDep,
    links: LinksDep,
    settings: SettingsDep,
    caller: Submitter,
    response: Response,
    # Plain strings and a list, without a null branch: a query parameter is absent, not null.
    tag: Annotated[
        list[Tag],
        Query(default_factory=list, max_length=20, description=f"repeatable: {TAGS_HELP}"),
    ],
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
    priority: Annotated[
        int, Query(ge=PRIORITY_RANGE[0], le=PRIORITY_RANGE[1], description=PRIORITY_HELP)
    ] = 0,
    name: Annotated[str, Query(max_length=200, description=NAME_HELP)] = "",
    note: Annotated[str, Query(max_length=4000, description=NOTE_HELP)] = "",
) -> ExperimentOut:
    """Queue one experiment (the body is its spec), with a name, tags and a note if given."""
    allowed_priority(caller, settings, priority)
    labels = Labels(name=name, tags=tag, note=note).given()
    key_ttl = timedelta(hours=settings.idempotency_key_hours)
    replay = submissions.replayed(session, spec, idempotency_key, key_ttl, caller.owner)
    if replay is not None:  # the stored answer, before any limit: a replay adds nothing
        response.status_code = status.HTTP_200_OK
        return present_experiments(session, links, [replay])[0]
    submissions.admit(session, settings, caller.owner, 1)
    experiment, created = submissions.submit(
        session, spec, idempotency_key, priority, caller.owner, labels
    )
    if not created:
        response.status_code = status.HTTP_200_OK
    return present_experiments(session, links, [experiment])[0]


def experiment_filter(
    status_: Annotated[Status | None, Query(alias="status")] = None,
    task: Annotated[str | None, Query(max_length=64)] = None,
    algorithm: Annotated[str | None, Query(max_length=32)] = None,
    sweep: Annotated[int | None, Query(ge=1, le=2**62)] = None,
    owner: Annotated[str | None, Query(max_length=64, description="the submitter")] = None,
    tag: Annotated[str | None, Query(max_length=64, description="only those with this tag")] = None,
    where: Annotated[list[WhereTerm], Query(max_length=20, description=WHERE_HELP)] = [],  # noqa: B006 (FastAPI copies a query's default)
) -> ExperimentFilter:
    terms = tuple(comparison(term) for term in where)
    return ExperimentFilter(status_, task, algorithm, sweep, owner, tag, terms)


Matching = Annotated[ExperimentFilter, Depends(experiment_filter)]


@router.get("", response_model=ExperimentPage)
def list_experiments(
    session: SessionDep,
    links: LinksDep,
    where: Matching,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=2**62)] = 0,
    sort: Annotated[
        SortKey, Query(description="the column to sort by; missing values last, ties by id")
    ] = "id",
    order: Annotated[
        Literal["asc", "desc"], Query(description="of `sort`; desc: highest (newest) first")
    ] = "asc",
) -> ExperimentPage:
    total, page = page_of_experiments(session, where, sort, order == "desc", limit, offset)
    return ExperimentPage(
        items=present_experiments(session, links, page), total=total, limit=limit, offset=offset
    )


# Beside /experiments, not below it: /experiments/{word} is an experiment's address.
groups_router = APIRouter(
    prefix="/experiment-groups",
    tags=["experiments"],
    dependencies=[ReadAccess],
    responses=error_responses(400, 401, 403, 429),
)


@groups_router.get("", response_model=list[ExperimentGroup])
def group_experiments_by(
    session: SessionDep,
    links: LinksDep,
    where: Matching,
    group_by: Annotated[
        list[GroupField],
        Query(
            min_length=1,
            max_length=5,
            description=f"fields to group by: {', '.join(GROUP_FIELDS)} or any spec field, a "
            "weighting's as weighting.kind (repeat the parameter for several)",
        ),
    ],
) -> list[ExperimentGroup]:
    unknown = [f for f in group_by if f not in GROUP_FIELDS and f not in SPEC_GROUP_FIELDS]
    if unknown:
        raise RequestValidationError(
            [
                {
                    "loc": ("query", "group_by"),
                    "type": "value_error",
                    "msg": f"{f!r} is neither a field of the runs table nor a spec field",
                    "input": f,
                }
                for f in unknown
            ]
        )
    _, experiments = page_of_experiments(session, where, limit=None)
    return group_experiments(present_experiments(session, links, experiments), group_by)


def version_tag(session: SessionDep, experiment: Experiment, what: str) -> str:
    """A weak ETag that changes whenever the resource can: status, rows, events, cancel flag."""
    rows, last_row, events = version_of(session, experiment.id)
    flags = f"{experiment.status}-{int(experiment.cancel_requested)}-{experiment.attempts}"
    return f'W/"{what}-{experiment.id}-{flags}-{rows}-{last_row}-{events}"'


def unchanged(request: Request, tag: str) -> Response | None:
    """304 when the client already holds this version (If-None-Match)."""
    if request.headers.get("if-none-match") == tag:
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers={"ETag": tag})
    return None


NOT_MODIFIED: dict[int | str, dict[str, Any]] = {
    304: {"description": "If-None-Match holds the current ETag"}
}


@router.get("/{experiment_id}", response_model=ExperimentOut, responses=NOT_MODIFIED)
def read_experiment(
    experiment: ExperimentDep,
    session: SessionDep,
    links: LinksDep,
    request: Request,
    response: Response,
) -> Any:
    tag = version_tag(session, experiment, "experiment")
    if (cached := unchanged(request, tag)) is not None:
        return cached
    response.headers["ETag"] = tag
    return present_experiments(session, links, [experiment])[0]


After = Annotated[int | None, Query(ge=-1, le=10**9, description="only epochs after this one")]


@router.get("/{experiment_id}/metrics", response_model=list[EpochMetrics], responses=NOT_MODIFIED)
def read_metrics(
    experiment: ExperimentDep,
    session: SessionDep,
    request: Request,
    response: Response,
    after: After = None,
) -> Any:
    tag = version_tag(session, experiment, f"metrics-after{after}")
    if (cached := unchanged(request, tag)) is not None:
        return cached
    response.headers["ETag"] = tag
    return metric_dicts(metric_rows(session, experiment.id, after))


@router.get(
    "/{experiment_id}/metrics.csv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}}, **NOT_MODIFIED},
)
def read_metrics_csv(
    experiment: ExperimentDep, session: SessionDep, request: Request, after: After = None
) -> Response:
    tag = version_tag(session, experiment, f"csv-after{after}")
    if (cached := unchanged(request, tag)) is not None:
        return cached
    rows = metric_dicts(metric_rows(session, experiment.id, after))
    response = csv_response(rows, f"experiment-{experiment.id}.csv")
    response.headers["ETag"] = tag
    return response


@router.patch("/{experiment_id}", response_model=ExperimentOut)
def update_experiment(
    experiment: ChangeableExperiment,
    changes: ExperimentPatch,
    session: SessionDep,
    links: LinksDep,
    settings: SettingsDep,
    caller: CallerDep,
) -> ExperimentOut:
    """Change the priority (a queued experiment moves in the queue at once), the name, the
    tags or the note; a field left out stays as it is."""
    if changes.priority is not None:
        allowed_priority(caller, settings, changes.priority)
        queue.set_priority(session, experiment, changes.priority)
    queue.relabel(session, experiment, changes.given())
    session.refresh(experiment)
    return present_experiments(session, links, [experiment])[0]


@router.post("/{experiment_id}/cancel", response_model=ExperimentOut)
def cancel_experiment(
    experiment: ChangeableExperiment, session: SessionDep, links: LinksDep
) -> ExperimentOut:
    if Status(experiment.status).is_final:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"experiment {experiment.id} is already {experiment.status}"
        )
    queue.request_cancel(session, experiment)
    session.refresh(experiment)
    return present_experiments(session, links, [experiment])[0]


@router.post(
    "/{experiment_id}/retry",
    response_model=ExperimentOut,
    responses={409: {"description": "the experiment is not failed or cancelled"}},
)
def retry_experiment(
    experiment: ChangeableExperiment, session: SessionDep, links: LinksDep, settings: SettingsDep
) -> ExperimentOut:
    """Queue a failed or cancelled experiment again; it resumes from its last checkpoint.
    It counts against its owner's quota as a submission does."""
    if experiment.status in (Status.FAILED, Status.CANCELLED):
        submissions.admit(session, settings, experiment.owner, 1)
    if not queue.retry(session, experiment):
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"experiment {experiment.id} is {experiment.status}; only failed or cancelled "
            "experiments can be retried",
        )
    session.refresh(experiment)
    return present_experiments(session, links, [experiment])[0]
