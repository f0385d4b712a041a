"""The dashboard at /: one server-rendered page, a little plain JavaScript, no build step."""

from __future__ import annotations

import functools
import json
from collections.abc import Iterable
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from core.spec import ALGORITHMS, ML1_TASKS
from service.models import FINAL_STATUSES, Status

router = APIRouter(include_in_schema=False)
PAGE = (Path(__file__).resolve().parents[1] / "static" / "dashboard.html").read_text()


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
    text = PAGE
    for placeholder, value in values.items():
        text = text.replace(placeholder, value)
    return text


@router.get("/", response_class=HTMLResponse)
def dashboard() -> str:
    return page()
