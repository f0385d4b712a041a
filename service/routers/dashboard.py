"""The dashboard at / and one page per experiment at /ui/experiments/{id}: server-rendered
pages, a little plain JavaScript over the JSON API, no build step."""

from __future__ import annotations

import functools
import html
import json
from collections.abc import Iterable
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from core.spec import ALGORITHMS, ML1_TASKS
from service.deps import SessionDep
from service.models import FINAL_STATUSES, Experiment, Status

router = APIRouter(include_in_schema=False)
STATIC = Path(__file__).resolve().parents[1] / "static"
PAGE = (STATIC / "dashboard.html").read_text()
EXPERIMENT_PAGE = (STATIC / "experiment.html").read_text()


def options(values: Iterable[str], selected: str | None = None) -> str:
    return "".join(f"<option{' selected' if v == selected else ''}>{v}</option>" for v in values)


@functools.cache
def page() -> str:
    """The page with the service's closed sets filled in; the same for every request."""
    values = {
        "{{TASK_OPTIONS}}": options(ML1_TASKS, selected="reach-v3"),
        "{{ALGORITHM_OPTIONS}}": options(ALGORITHMS),
        "{{STATUS_OPTIONS}}": options([s.value for s in Status]),
        "{{TASK_FILTER_OPTIONS}}": options(ML1_TASKS),
        "{{FINAL_STATUSES}}": json.dumps(sorted(FINAL_STATUSES)),
        "{{RUNNING}}": Status.RUNNING,
    }
    return filled(PAGE, values)


def filled(template: str, values: dict[str, str]) -> str:
    for placeholder, value in values.items():
        template = template.replace(placeholder, value)
    return template


@router.get("/", response_class=HTMLResponse)
def dashboard() -> str:
    return page()


@router.get("/ui/experiments/{experiment_id}", response_class=HTMLResponse)
def experiment_page(experiment_id: str, session: SessionDep) -> HTMLResponse:
    """Status and history, the resolved spec, curves, the metric table and downloads; live
    while the experiment runs. An id that names no experiment gets a page that says so."""
    valid = experiment_id.isdigit() and len(experiment_id) < 19  # an SQL integer
    found = session.get(Experiment, int(experiment_id)) if valid else None
    if found is None:
        return HTMLResponse(
            "<!doctype html><meta charset='utf-8'><title>not found</title>"
            f"<h1>No experiment {html.escape(experiment_id)}</h1>"
            "<p><a href='/'>all experiments</a></p>",
            status_code=404,
        )
    values = {"{{ID}}": str(found.id), "{{FINAL_STATUSES}}": json.dumps(sorted(FINAL_STATUSES))}
    return HTMLResponse(filled(EXPERIMENT_PAGE, values))
