"""A sequential sweep: each seed's pair of final scores in the sweep's seed order, the
design's answer over them (core/analysis/sequential.py), and the stop that answer makes.

The stop is taken in the transaction that records a run's success, under a lock on the
sweep's row, so two runs finishing at once both count and the sweep stops exactly once."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from core.analysis.sequential import Design, Look, StoppingRule, Verdict, decide
from core.numbers import finite_or_none
from service.storage.db import changed
from service.storage.models import METRIC, Experiment, MetricRow, StatusEvent, Sweep, utcnow
from service.storage.status import Status


def stored_design(design: Design) -> dict[str, Any]:
    """The design as JSON (an infinite bound, a look that cannot stop, as null)."""
    bounds = [finite_or_none(b) for b in design.bounds]
    return {"alpha": design.alpha, "margin": design.margin, "looks": design.looks, "bounds": bounds}


def design_of(sweep: Sweep) -> Design | None:
    if sweep.design is None:
        return None
    d = sweep.design
    bounds = tuple(math.inf if b is None else b for b in d["bounds"])
    return Design(d["alpha"], d["margin"], tuple(d["looks"]), bounds)


def rule_of(sweep: Sweep) -> StoppingRule:
    return StoppingRule.model_validate(sweep.request["stopping_rule"])


@dataclass(frozen=True)
class SequentialState:
    """Where a sequential sweep stands: its looks so far, and its answer (GO_ON: none yet)."""

    rule: StoppingRule
    design: Design
    differences: list[float]  # one a seed, in the sweep's seed order, while both arms scored
    looks: list[Look]
    verdict: Verdict
    waiting_for: str | None  # the run the next pair needs, while the sweep goes on

    @property
    def max_pairs(self) -> int:
        return self.design.looks[-1]


def paired_differences(
    session: Session, sweep: Sweep, rule: StoppingRule, pairs: int
) -> tuple[list[float], str | None]:
    """A - B of each seed's final scores, from the first seed on while both arms of a seed
    have one; and what the next seed's pair waits for (None when every pair is in)."""
    members = {
        (seed, algorithm): (experiment_id, status)
        for experiment_id, seed, algorithm, status in session.execute(
            select(Experiment.id, Experiment.seed, Experiment.algorithm, Experiment.status).where(
                Experiment.sweep_id == sweep.id
            )
        )
    }
    column = METRIC[rule.statistic]
    ids = [experiment_id for experiment_id, _ in members.values()]
    scores: dict[int, float] = dict(
        session.execute(
            select(MetricRow.experiment_id, column).where(
                MetricRow.experiment_id.in_(ids), column.is_not(None)
            )
        ).all()
    )
    differences: list[float] = []
    for seed in sweep.request["seeds"][:pairs]:
        pair = [members[(seed, arm)] for arm in rule.arms]
        missing = [
            (i, status) for i, status in pair if status != Status.SUCCEEDED or i not in scores
        ]
        if missing:
            experiment_id, status = missing[0]
            return differences, f"experiment {experiment_id} (seed {seed}), {status}"
        differences.append(scores[pair[0][0]] - scores[pair[1][0]])
    return differences, None


def sequential_state(session: Session, sweep: Sweep) -> SequentialState | None:
    """None for a sweep without a stopping rule."""
    design = design_of(sweep)
    if design is None:
        return None
    rule = rule_of(sweep)
    differences, waiting = paired_differences(session, sweep, rule, design.looks[-1])
    if sweep.verdict is not None:  # what stopped it: later runs (overrun) decide nothing
        differences = differences[: sweep.verdict_pairs]
    looks = decide(design, differences)
    verdict = looks[-1].verdict if looks else Verdict.GO_ON
    return SequentialState(
        rule, design, differences, looks, verdict, waiting if verdict == Verdict.GO_ON else None
    )


def stop_if_answered(session: Session, sweep_id: int) -> None:
    """After a run of the sweep succeeded, in its transaction: if the design now answers,
    record the answer and cancel the sweep's queued runs (running ones stop after their
    epoch); every finished run stays."""
    sweep = session.scalar(select(Sweep).where(Sweep.id == sweep_id).with_for_update())
    if sweep is None or sweep.design is None or sweep.verdict is not None:
        return
    state = sequential_state(session, sweep)
    if state is None or state.verdict == Verdict.GO_ON:
        return
    sweep.verdict, sweep.verdict_pairs = state.verdict, state.looks[-1].pairs
    sweep.decided_at = utcnow()
    reason = f"sweep {sweep.id} answered after {sweep.verdict_pairs} pairs: {state.verdict}"
    cancel_members(session, sweep.id, reason)


def cancel_members(session: Session, sweep_id: int, reason: str) -> int:
    """The sweep's queued runs cancelled at once (with `reason` in their history), its
    running ones asked to stop after their epoch; finished ones stay. Not committed. How
    many were queued or running."""
    queued = session.scalars(
        update(Experiment)
        .where(Experiment.sweep_id == sweep_id, Experiment.status == Status.QUEUED)
        .values(status=Status.CANCELLED, finished_at=utcnow())
        .returning(Experiment.id)
    ).all()
    for experiment_id in queued:
        session.add(
            StatusEvent(experiment_id=experiment_id, status=Status.CANCELLED, reason=reason)
        )
    running = changed(
        session,
        update(Experiment)
        .where(Experiment.sweep_id == sweep_id, Experiment.status == Status.RUNNING)
        .values(cancel_requested=True),
    )
    return len(queued) + running.rowcount
