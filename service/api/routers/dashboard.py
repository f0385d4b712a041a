"""The dashboard at / and one page per experiment at /ui/experiments/{id}: server-rendered
pages, a little plain JavaScript over the JSON API, no build step."""

from __future__ import annotations

import functools
import html
import json
from collections.abc import Iterable
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse, Response
from sqlalchemy import select

from core.envs import TASK_SETS, n_tasks, set_classes
from core.spec import ALGORITHMS, ML1_TASKS
from service.api.deps import SessionDep
from service.api.schemas import MAX_COMPARED
from service.storage.models import FINAL_STATUSES, Experiment, Status, Sweep

router = APIRouter(include_in_schema=False)
STATIC = Path(__file__).resolve().parents[1] / "static"
PAGE = (STATIC / "dashboard.html").read_text()
EXPERIMENT_PAGE = (STATIC / "experiment.html").read_text()
COMPARE_PAGE = (STATIC / "compare.html").read_text()
KEY_SCRIPT = (STATIC / "key.js").read_text()


def options(values: Iterable[str], selected: str | None = None) -> str:
    return "".join(f"<option{' selected' if v == selected else ''}>{v}</option>" for v in values)


@functools.cache
def page() -> str:
    """The page with the service's closed sets filled in; the same for every request."""
    values = {
        "{{TASK_OPTIONS}}": options(ML1_TASKS + tuple(TASK_SETS), selected="reach-v3"),
        "{{ALGORITHM_OPTIONS}}": options(ALGORITHMS),
        "{{STATUS_OPTIONS}}": options([s.value for s in Status]),
        "{{TASK_FILTER_OPTIONS}}": options(ML1_TASKS + tuple(TASK_SETS)),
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


@router.get("/ui/key.js")
def key_script() -> Response:
    """What every page loads first: asks for a key when the service wants one."""
    return Response(KEY_SCRIPT, media_type="text/javascript")


@router.get("/ui/experiments/{experiment_id}", response_class=HTMLResponse)
def experiment_page(experiment_id: str, session: SessionDep) -> HTMLResponse:
    """Status and history, the resolved spec, curves, the metric table and downloads; live
    while the experiment runs. An id that names no experiment gets a page that says so."""
    found = session.get(Experiment, int(experiment_id)) if is_id(experiment_id) else None
    if found is None:
        return not_found(f"No experiment {experiment_id}")
    task = found.resolved_spec.task
    classes = {split: set_classes(task, split) for split in ("train", "test")}
    values = {
        "{{ID}}": str(found.id),
        "{{FINAL_STATUSES}}": json.dumps(sorted(FINAL_STATUSES)),
        "{{CLASSES}}": json.dumps(classes),
        "{{LAST_GOAL}}": str(n_tasks(task, "test") - 1),
    }
    return HTMLResponse(filled(EXPERIMENT_PAGE, values))


def is_id(text: str) -> bool:
    return text.isdigit() and len(text) < 19  # within SQL integers


def not_found(message: str) -> HTMLResponse:
    return HTMLResponse(
        "<!doctype html><meta charset='utf-8'><title>not found</title>"
        f"<h1>{html.escape(message)}</h1><p><a href='/'>all experiments</a></p>",
        status_code=404,
    )


@router.get("/ui/compare", response_class=HTMLResponse)
def compare_page(session: SessionDep, ids: str = "", sweep: str = "") -> HTMLResponse:
    """Experiments side by side (`?ids=1,2,3`, or every run of `?sweep=ID`): curves by arm
    with the mean and a band over seeds, any metric at a chosen epoch, the fields of the
    spec that differ, and Table I with the paired evaluation where seeds pair."""
    if sweep:
        found_sweep = session.get(Sweep, int(sweep)) if is_id(sweep) else None
        if found_sweep is None:
            return not_found(f"No sweep {sweep}")
        wanted = sorted(e.id for e in found_sweep.experiments)
    else:
        parts = [p for p in ids.split(",") if p]
        if not parts or not all(map(is_id, parts)):
            return not_found(f"No experiments {ids!r}: give ?ids=1,2,3 or ?sweep=ID")
        wanted = sorted({int(p) for p in parts})
    if not wanted or len(wanted) > MAX_COMPARED:
        return not_found(f"Compare 1 to {MAX_COMPARED} experiments, not {len(wanted)}")
    known = set(session.scalars(select(Experiment.id).where(Experiment.id.in_(wanted))))
    if missing := [i for i in wanted if i not in known]:
        return not_found(f"No experiments {', '.join(map(str, missing))}")
    return HTMLResponse(filled(COMPARE_PAGE, {"{{IDS}}": json.dumps(wanted)}))
