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

from core.envs.tasks import TASK_SETS
from core.run.metrics import COLUMN_MEANINGS, SCALAR_COLUMNS
from core.specs.constraints import ML1_TASKS
from core.specs.model import ALGORITHMS
from service.api.schemas import MAX_COMPARED
from service.storage.status import FINAL_STATUSES, Status

router = APIRouter(include_in_schema=False)
STATIC = Path(__file__).resolve().parents[1] / "static"
PAGES = ("dashboard", "experiment", "compare")
PAGE, EXPERIMENT_PAGE, COMPARE_PAGE = ((STATIC / f"{name}.html").read_text() for name in PAGES)


def options(values: Iterable[str], selected: str | None = None) -> str:
    return "".join(f"<option{' selected' if v == selected else ''}>{v}</option>" for v in values)


# The curves' metrics: every scalar column of the metric row, in four groups, by name.
METRIC_GROUPS = ("success", "returns", "optimisation", "time")
METRIC_LABELS = {
    "test_success": "meta-test success",
    "train_success_post": "meta-train success after adaptation",
    "train_success_pre": "meta-train success before adaptation",
    "mean_kl": "mean KL",
    "mean_surrogate": "mean surrogate loss",
}


def metric_group(column: str) -> str:
    if "success" in column:
        return "success"
    if "return" in column:
        return "returns"
    if column.endswith("_seconds"):
        return "time"
    return "optimisation"


def metric_options(selected: str) -> str:
    """<optgroup>s of every scalar metric column, each option titled with its meaning."""
    out = []
    for group in METRIC_GROUPS:
        members = [c for c in SCALAR_COLUMNS if metric_group(c) == group]
        items = "".join(
            f'<option value="{c}" title="{html.escape(COLUMN_MEANINGS[c])}"'
            f"{' selected' if c == selected else ''}>{METRIC_LABELS.get(c, c)}</option>"
            for c in members
        )
        out.append(f'<optgroup label="{group}">{items}</optgroup>')
    return "".join(out)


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


# The pages' scripts, served as files: the CSP lets no inline script run (guards.py).
SCRIPTS = {
    name: (STATIC / f"{name}.js").read_text() for name in ("key", "page", "charts", "docs", *PAGES)
}


@router.get("/ui/{name}.js")
def script(name: str) -> Response:
    """key.js, which every page loads first (it asks for a key when the service wants
    one), page.js, the helpers every page shares, and each page's own script (docs.js:
    the API docs')."""
    if name not in SCRIPTS:
        return Response("not found", status_code=404, media_type="text/plain")
    return Response(SCRIPTS[name], media_type="text/javascript")


# The shells below carry no data of the service's: each page's script reads what it shows
# from the API, with the key where reads need one (METARL_READ_AUTH). So the server looks
# nothing up for them, and tells nobody whether an experiment or a sweep exists; a malformed
# address (a word where an id goes) is all it refuses.


@router.get("/ui/experiments/{experiment_id}", response_class=HTMLResponse)
def experiment_page(experiment_id: str) -> HTMLResponse:
    """Status and history, the resolved spec, curves, the metric table and downloads; live
    while the experiment runs. An id that names no experiment gets a page that says so."""
    if not is_id(experiment_id):
        return not_found(f"No experiment {experiment_id}")
    return HTMLResponse(experiment_shell())


@functools.cache
def experiment_shell() -> str:
    return filled(
        EXPERIMENT_PAGE,
        {
            "{{FINAL_STATUSES}}": json.dumps(sorted(FINAL_STATUSES)),
            "{{METRIC_OPTIONS}}": metric_options("train_return_post"),
        },
    )


def is_id(text: str) -> bool:
    return text.isdigit() and len(text) < 19  # within SQL integers


def not_found(message: str) -> HTMLResponse:
    return HTMLResponse(
        "<!doctype html><meta charset='utf-8'><title>not found</title>"
        f"<h1>{html.escape(message)}</h1><p><a href='/'>all experiments</a></p>",
        status_code=404,
    )


@router.get("/ui/compare", response_class=HTMLResponse)
def compare_page(ids: str = "", sweep: str = "") -> HTMLResponse:
    """Experiments side by side (`?ids=1,2,3`, or every run of `?sweep=ID`): curves of any
    metric by arm on any axis, smoothed, with a centre and a band over seeds, its value at a
    chosen epoch, the fields of the
    spec that differ, and Table I with the paired evaluation where seeds pair."""
    if sweep:
        if not is_id(sweep):
            return not_found(f"No sweep {sweep}")
    else:
        parts = {p for p in ids.split(",") if p}
        if not parts or not all(map(is_id, parts)):
            return not_found(f"No experiments {ids!r}: give ?ids=1,2,3 or ?sweep=ID")
        if len(parts) > MAX_COMPARED:
            return not_found(f"Compare 1 to {MAX_COMPARED} experiments, not {len(parts)}")
    return HTMLResponse(compare_shell())


@functools.cache
def compare_shell() -> str:
    return filled(COMPARE_PAGE, {"{{METRIC_OPTIONS}}": metric_options("test_success")})
