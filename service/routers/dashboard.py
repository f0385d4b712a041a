"""The dashboard at /: one server-rendered page, a little plain JavaScript, no build step."""

from __future__ import annotations

import json
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from core.spec import ALGORITHMS, ML1_TASKS
from service.models import FINAL_STATUSES, Status

router = APIRouter(include_in_schema=False)
PAGE = (Path(__file__).resolve().parents[1] / "static" / "dashboard.html").read_text()


@router.get("/", response_class=HTMLResponse)
def dashboard() -> str:
    tasks = "".join(
        f"<option{' selected' if t == 'reach-v3' else ''}>{t}</option>" for t in ML1_TASKS
    )
    algorithms = "".join(f"<option>{a}</option>" for a in ALGORITHMS)
    values = {
        "{{TASK_OPTIONS}}": tasks,
        "{{ALGORITHM_OPTIONS}}": algorithms,
        "{{STATUS_OPTIONS}}": "".join(f"<option>{s.value}</option>" for s in Status),
        "{{TASK_FILTER_OPTIONS}}": "".join(f"<option>{t}</option>" for t in ML1_TASKS),
        "{{FINAL_STATUSES}}": json.dumps(sorted(FINAL_STATUSES)),
        "{{RUNNING}}": Status.RUNNING,
    }
    page = PAGE
    for placeholder, value in values.items():
        page = page.replace(placeholder, value)
    return page
