"""Curves and the paper's table: plots of experiments and sweeps, and the sweep report."""

from __future__ import annotations

from dataclasses import asdict
from textwrap import fill
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, HTTPException, Path, Query, Response
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse

from core.algo.policy import policy_file
from core.analysis.report import build_report
from core.analysis.runs import Run
from core.analysis.sequential import Design, in_words
from core.envs.tasks import GOALS_PER_CLASS, MAX_HELD_OUT_CLASSES, n_tasks
from core.run.video import record, to_gif
from service.api.deps import (
    ExperimentDep,
    LinksDep,
    ReadAccess,
    SessionDep,
    SweepDep,
    VideosDep,
)
from service.api.links import Links
from service.api.plots import render, render_looks
from service.api.presenters import metric_dicts, sequential_out
from service.api.report_pages import sequential_section, to_html, to_markdown
from service.api.schemas import MAX_COMPARED, error_responses
from service.storage import checkpoints
from service.storage.models import Experiment
from service.storage.results import experiments_by_id, metric_rows_of
from service.storage.sequential import SequentialState, sequential_state
from service.storage.status import Status

router = APIRouter(
    tags=["results"], dependencies=[ReadAccess], responses=error_responses(400, 401, 404, 413, 429)
)
MEDIA = {"svg": "image/svg+xml", "png": "image/png"}
NO_RULE = Design(0.05, 0.05, (2,), (0.0,))  # the axes of an empty looks figure
Format = Annotated[str, Path(pattern="^(svg|png)$")]


def load_runs(session: SessionDep, experiments: list[Experiment]) -> list[Run]:
    rows = metric_rows_of(session, [e.id for e in experiments])
    runs = []
    for e in experiments:
        spec = e.resolved_spec
        finished = e.status == Status.SUCCEEDED
        weights = spec.weighting_config() if spec.uses_spsa else None
        runs.append(
            Run(e.id, e.task, spec.arm, e.seed, finished, metric_dicts(rows[e.id]), weights)
        )
    return runs


@router.get(
    "/experiments/{experiment_id}/plot.{fmt}",
    response_class=Response,
    responses={200: {"content": {"image/svg+xml": {}, "image/png": {}}}},
)
def experiment_plot(experiment: ExperimentDep, fmt: Format, session: SessionDep) -> Response:
    title = f"experiment {experiment.id}: {experiment.algorithm} seed {experiment.seed}"
    return Response(render(load_runs(session, [experiment]), fmt, title), media_type=MEDIA[fmt])


@router.get(
    "/sweeps/{sweep_id}/plot.{fmt}",
    response_class=Response,
    responses={200: {"content": {"image/svg+xml": {}, "image/png": {}}}},
)
def sweep_plot(sweep: SweepDep, fmt: Format, session: SessionDep) -> Response:
    runs = load_runs(session, list(sweep.experiments))
    return Response(render(runs, fmt, f"sweep {sweep.id}"), media_type=MEDIA[fmt])


@router.get(
    "/sweeps/{sweep_id}/looks.{fmt}",
    response_class=Response,
    responses={200: {"content": {"image/svg+xml": {}, "image/png": {}}}},
)
def sweep_looks_plot(sweep: SweepDep, fmt: Format, session: SessionDep) -> Response:
    """A sequential sweep's repeated intervals after each look, its boundaries and margin
    (a note on an empty figure for a sweep without a stopping rule)."""
    state = sequential_state(session, sweep)
    if state is None:
        image = render_looks(("-", "-"), NO_RULE, [], fmt, f"sweep {sweep.id}: no stopping rule")
    else:
        title = f"sweep {sweep.id}: {in_words(state.rule.pair, state.design, state.looks)}"
        image = render_looks(state.rule.pair, state.design, state.looks, fmt, fill(title, 75))
    return Response(image, media_type=MEDIA[fmt])


EpochQuery = Annotated[
    int | None,
    Query(ge=0, le=10**9, description="default: latest; else a meta-tested epoch"),
]


def kept_policy(session: SessionDep, experiment: Experiment, epoch: int | None) -> tuple[int, Any]:
    """(epoch, theta) of the latest checkpoint or of a kept epoch; a 404 that says which are
    kept."""
    found = checkpoints.policy_at(session, experiment.id, epoch)
    if found is None:
        kept = checkpoints.kept_policy_epochs(session, experiment.id)
        if not kept:
            raise HTTPException(404, f"experiment {experiment.id} has no checkpoint yet")
        raise HTTPException(
            404, f"no policy kept after epoch {epoch}; kept: {', '.join(map(str, kept))}"
        )
    return found


@router.get(
    "/experiments/{experiment_id}/policy",
    response_class=Response,
    responses={
        200: {"content": {"application/octet-stream": {}}},
        404: {"description": "no checkpoint yet, or not of that epoch"},
    },
)
def experiment_policy(
    experiment: ExperimentDep, session: SessionDep, epoch: EpochQuery = None
) -> Response:
    """The trained policy as a torch file (see the README's loader): of the latest
    checkpoint, or of `epoch` (the policy is kept after every meta-tested epoch)."""
    kept_epoch, theta = kept_policy(session, experiment, epoch)
    spec = experiment.resolved_spec
    metadata = {
        "experiment_id": experiment.id,
        "epoch": kept_epoch,
        "spec": spec.model_dump(mode="json"),
    }
    name = f"experiment-{experiment.id}-epoch-{kept_epoch}.pt"
    return Response(
        policy_file(spec.policy_config(), theta, metadata),
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.get(
    "/experiments/{experiment_id}/video",
    response_class=Response,
    responses={
        200: {"content": {"image/gif": {}}},
        202: {
            "description": "rendering: ask again after Retry-After seconds",
            "content": {"application/json": {}},
        },
        404: {"description": "no checkpoint yet, not of that epoch, or no such goal"},
    },
)
def experiment_video(
    experiment: ExperimentDep,
    session: SessionDep,
    videos: VideosDep,
    epoch: EpochQuery = None,
    goal: Annotated[
        int,
        Query(
            ge=0,
            le=MAX_HELD_OUT_CLASSES * GOALS_PER_CLASS - 1,
            description="held-out goal (ML1: 0-49)",
        ),
    ] = 0,
) -> Response:
    """The policy (latest, or of a kept `epoch`) on held-out goal `goal`: its first episode
    before adaptation, then after, each with its class, goal and success so far on the
    frame, as an animated GIF (core/run/video.py). The first ask starts its rendering in the
    background (seconds to a minute) and gets 202 with Retry-After; once rendered it is
    served from data_dir/videos/ at once."""
    spec = experiment.resolved_spec
    if goal >= n_tasks(spec.task, "test"):
        # Not a malformed request: this experiment's task has no such goal.
        last = n_tasks(spec.task, "test") - 1
        raise HTTPException(404, f"{spec.task} has no held-out goal {goal} (0-{last})")
    kept_epoch, theta = kept_policy(session, experiment, epoch)
    name = f"experiment-{experiment.id}-epoch-{kept_epoch}-goal-{goal}.gif"
    path = videos.ready(name, lambda: to_gif(record(spec, theta, goal)))
    if path is None:
        return JSONResponse(
            {"detail": f"rendering {name}: ask again in a few seconds", "status": "rendering"},
            status_code=202,
            headers={"Retry-After": str(VIDEO_RETRY_SECONDS)},
        )
    return Response(
        path.read_bytes(),
        media_type="image/gif",
        headers={"Content-Disposition": f'inline; filename="{name}"'},
    )


VIDEO_RETRY_SECONDS = 2


ReportFormat = Annotated[
    Literal["json", "md", "html"] | None,
    Query(description="json, md or html; unset: html for a browser (Accept: text/html), else json"),
]
Accept = Annotated[str, Header(include_in_schema=False)]
Threshold = Annotated[float, Query(ge=0.0, le=1.0)]


def report_response(
    runs: list[Run],
    title: str,
    curves: str | None,
    format: str | None,
    threshold: float,
    accept: str,
    links: Links,
    compare: str,
    sequential: tuple[SequentialState, str] | None = None,
) -> Response:
    """The report in the format asked for (or that a browser reads); as a page, it links to
    the dashboard, the comparison of its runs (`compare`) and each run's page. A sequential
    sweep's report opens with its stopping rule (with the address of its looks figure)."""
    if format is None:  # a link opened in a browser reads as a page
        format = "html" if accept.split(",")[0].strip().startswith("text/html") else "json"
    report = build_report(runs, threshold)
    first = None
    if sequential is not None:
        state, figure = sequential
        first = (sequential_section(state.rule, state.design, state.looks), figure)
    if format == "md":
        text = to_markdown(report, None if first is None else first[0])
        return PlainTextResponse(text, media_type="text/markdown")
    if format == "html":
        pages = [("all experiments", links.dashboard), ("compare these runs", compare)]
        pages += [
            (f"experiment {r.experiment_id}", links.experiment(r.experiment_id)["page"])
            for r in runs
        ]
        return HTMLResponse(to_html(report, title, curves=curves, links=pages, first=first))
    body = asdict(report)
    if sequential is not None:
        body["sequential"] = sequential_out(sequential[0]).model_dump(mode="json")
    return JSONResponse(body)


@router.get(
    "/sweeps/{sweep_id}/report",
    response_class=Response,
    responses={200: {"content": {"application/json": {}, "text/markdown": {}, "text/html": {}}}},
)
def sweep_report(
    sweep: SweepDep,
    session: SessionDep,
    links: LinksDep,
    format: ReportFormat = None,
    threshold: Threshold = 0.5,
    accept: Accept = "",
) -> Response:
    runs = load_runs(session, list(sweep.experiments))
    own = links.sweep(sweep.id)
    title = f"sweep {sweep.id}" + (f": {sweep.name}" if sweep.name else "")
    state = sequential_state(session, sweep)
    return report_response(
        runs,
        title,
        own["plot"],
        format,
        threshold,
        accept,
        links,
        compare=own["compare"],
        sequential=None if state is None else (state, own["looks"]),
    )


@router.get(
    "/reports",
    response_class=Response,
    responses={200: {"content": {"application/json": {}, "text/markdown": {}, "text/html": {}}}},
)
def experiments_report(
    session: SessionDep,
    links: LinksDep,
    ids: Annotated[
        str,
        Query(
            pattern=r"^\d{1,18}(,\d{1,18})*$",
            max_length=4000,
            description=f"experiment ids, comma-separated (at most {MAX_COMPARED}); runs of "
            "one arm are grouped, seeds pair across arms",
        ),
    ],
    format: ReportFormat = None,
    threshold: Threshold = 0.5,
    accept: Accept = "",
) -> Response:
    """The sweep report's sections (Table I, the paired evaluation, the weights) for any
    set of experiments: how the comparison page puts arms side by side."""
    wanted = sorted({int(i) for i in ids.split(",")})
    if len(wanted) > MAX_COMPARED:  # the comparison page's limit too
        raise HTTPException(422, f"ids: at most {MAX_COMPARED} experiments, got {len(wanted)}")
    found = experiments_by_id(session, wanted)
    missing = sorted(set(wanted) - {e.id for e in found})
    if missing:
        raise HTTPException(404, f"no experiments {', '.join(map(str, missing))}")
    runs = load_runs(session, found)
    compare = links.compared([r.experiment_id for r in runs])
    return report_response(
        runs, "comparison", None, format, threshold, accept, links, compare=compare
    )
