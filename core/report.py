"""The paper's Table I from stored metrics: max success per run, averaged over seeds.

Per algorithm and phase (train = post-adaptation meta-train, test = meta-test): the maximum
success rate over a run's epochs, mean and spread over seeds per task, then the mean over
tasks; the relative change against `maml`; and the env steps and wall time at which a run
first reaches a success threshold. Unfinished runs are reported apart, never averaged in.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from typing import Any

PHASES = {"train": "train_success_post", "test": "test_success"}


@dataclass(frozen=True)
class Run:
    experiment_id: int
    task: str
    algorithm: str
    seed: int
    finished: bool
    rows: list[dict[str, Any]]  # metric rows ordered by epoch


def ema(values: list[float], coefficient: float = 0.8) -> list[float]:
    """ema_t = c * ema_{t-1} + (1 - c) * x_t, started at the first value (the paper's figures)."""
    out: list[float] = []
    for x in values:
        out.append(x if not out else coefficient * out[-1] + (1 - coefficient) * x)
    return out


def max_success(run: Run, phase: str) -> float | None:
    values = [r[PHASES[phase]] for r in run.rows if r[PHASES[phase]] is not None]
    return max(values) if values else None


def first_reach(run: Run, phase: str, threshold: float) -> tuple[int | None, float | None]:
    """(env steps, wall seconds) at the first epoch whose success is >= threshold."""
    seconds = 0.0
    for r in run.rows:
        seconds += r["epoch_seconds"]
        value = r[PHASES[phase]]
        if value is not None and value >= threshold:
            return r["env_steps"], seconds
    return None, None


def _mean(values: list[float]) -> float | None:
    return statistics.fmean(values) if values else None


def _std(values: list[float]) -> float | None:
    return statistics.pstdev(values) if len(values) > 1 else (0.0 if values else None)


@dataclass
class Cell:
    mean: float | None
    std: float | None
    n_seeds: int
    steps_to_threshold: float | None  # mean over the seeds that reached it
    seconds_to_threshold: float | None
    reached: int  # seeds that reached the threshold


@dataclass
class Report:
    threshold: float
    tasks: list[str]
    algorithms: list[str]
    # table[phase][algorithm][task or "mean"]
    table: dict[str, dict[str, dict[str, Cell]]] = field(default_factory=dict)
    relative_to_maml: dict[str, dict[str, float | None]] = field(default_factory=dict)
    unfinished: list[int] = field(default_factory=list)


def build_report(runs: list[Run], threshold: float = 0.5) -> Report:
    finished = [r for r in runs if r.finished]
    tasks = sorted({r.task for r in runs})
    algorithms = sorted({r.algorithm for r in runs}, key=lambda a: (a != "maml", a))
    report = Report(
        threshold,
        tasks,
        algorithms,
        unfinished=sorted(r.experiment_id for r in runs if not r.finished),
    )
    for phase in PHASES:
        report.table[phase] = {}
        for algorithm in algorithms:
            cells: dict[str, Cell] = {}
            for task in tasks:
                group = [r for r in finished if r.task == task and r.algorithm == algorithm]
                maxima = [m for r in group if (m := max_success(r, phase)) is not None]
                reached = [first_reach(r, phase, threshold) for r in group]
                reached = [x for x in reached if x[0] is not None]
                cells[task] = Cell(
                    _mean(maxima),
                    _std(maxima),
                    len(maxima),
                    _mean([s for s, _ in reached]),
                    _mean([t for _, t in reached]),
                    len(reached),
                )
            per_task = [c.mean for c in cells.values() if c.mean is not None]
            complete = len(per_task) == len(tasks)
            cells["mean"] = Cell(
                _mean(per_task) if complete else None,
                _std(per_task) if complete else None,
                min((c.n_seeds for c in cells.values()), default=0),
                None,
                None,
                0,
            )
            report.table[phase][algorithm] = cells
        baseline = report.table[phase].get("maml", {}).get("mean")
        report.relative_to_maml[phase] = {
            a: (
                None
                if baseline is None or baseline.mean in (None, 0) or cells["mean"].mean is None
                else cells["mean"].mean / baseline.mean - 1
            )
            for a, cells in report.table[phase].items()
        }
    return report


def _fmt(value: float | None, pattern: str = "{:.3f}") -> str:
    return "-" if value is None else pattern.format(value)


def table_rows(report: Report, phase: str) -> list[list[str]]:
    """One phase of the table as text cells, the header first (shared by md and html)."""
    header = ["algorithm", *report.tasks, "mean", "vs maml", "steps to threshold"]
    rows = [header]
    for algorithm, cells in report.table[phase].items():
        row = [algorithm]
        row += [
            f"{_fmt(cells[t].mean)} ± {_fmt(cells[t].std)} (n={cells[t].n_seeds})"
            for t in report.tasks
        ]
        row += [
            _fmt(cells["mean"].mean),
            _fmt(report.relative_to_maml[phase][algorithm], "{:+.1%}"),
            ", ".join(f"{t}: {_fmt(cells[t].steps_to_threshold, '{:.2e}')}" for t in report.tasks),
        ]
        rows.append(row)
    return rows


def report_caption(report: Report) -> str:
    return f"Maximum success rate, mean ± std over seeds (threshold {report.threshold})"


def to_markdown(report: Report) -> str:
    lines = [report_caption(report), ""]
    for phase in PHASES:
        header, *rows = table_rows(report, phase)
        lines += [f"### {phase}", "", "| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        lines.append("")
    if report.unfinished:
        lines.append(f"Not finished (left out): experiments {report.unfinished}")
    return "\n".join(lines)
