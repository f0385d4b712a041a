"""The dashboard at /: one server-rendered page, a little plain JavaScript, no build step."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from core.spec import ALGORITHMS, ML1_TASKS

router = APIRouter(include_in_schema=False)
PAGE = (Path(__file__).resolve().parents[1] / "static" / "dashboard.html").read_text()


@router.get("/", response_class=HTMLResponse)
def dashboard() -> str:
    tasks = "".join(
        f"<option{' selected' if t == 'reach-v3' else ''}>{t}</option>" for t in ML1_TASKS
    )
    algorithms = "".join(f"<option>{a}</option>" for a in ALGORITHMS)
    return PAGE.replace("{{TASK_OPTIONS}}", tasks).replace("{{ALGORITHM_OPTIONS}}", algorithms)
