"""How a run's multi-task weights moved and what they learned: the range of the applied
relative weights p_i, their correlation with the signal that fed them, with the design at
the run's estimates and with the optimum in hindsight."""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from core.analysis.paired import mean_or_none
from core.analysis.runs import Run
from core.weighting import rules
from core.weighting.rules import correlation


@dataclass
class WeightTrace:
    """How one run's multi-task weights moved and what they learned.

    - low, high: the range of the relative weights p_i (mean 1) applied in the objective;
    - mean_corr: the mean over epochs of Pearson's r between p and the per-task signal that
      fed the update (r > 0: tasks with a larger signal weigh more; with the return gap as
      the signal, the hard ones);
    - moves: the mean number of epochs in which an entry of the weighting's x changed (an
      entry is updated only in epochs that sample it, and not where it sits at its clip);
    - learned_corr: r, over the entries of x, between x after the last epoch and the mean
      signal each entry was fed in the epochs that updated x. Every weighting's optimum
      grows with the signal (w^2 = l, s = ln l, eta = l / tau), so the designed sign is
      positive for all of them;
    - signal_repeatability: r, over the train tasks drawn more than once, between a task's
      first signal and the mean of its later ones: how much of the signal is the task's;
    - design_corr: the mean over epochs of r(applied p, the optimum at the estimates the run
      had before the epoch), as logged (1 where only the design is applied);
    - hindsight_corr: the mean over epochs of r(applied p, the optimum at each entry's mean
      signal over the whole run, centred per epoch): the weights that were right after all.
    """

    arm: str
    task: str
    seed: int
    low: float
    high: float
    mean_corr: float | None
    epochs_with_corr: int  # the weights vary (after the warm-up): r is defined
    moves: float | None
    learned_corr: float | None
    signal_repeatability: float | None
    design_corr: float | None
    hindsight_corr: float | None


def _pearson(x: list[float], y: list[float]) -> float | None:
    """Pearson's r; None for fewer than 3 pairs or a constant vector."""
    if len(x) < 3:
        return None
    return correlation(torch.tensor(x, dtype=torch.float64), torch.tensor(y, dtype=torch.float64))


def update_rows(run: Run) -> list[dict[str, Any]]:
    """The rows of the epochs whose SPSA step changed x: x differs from the epoch before's
    (in the first epoch: x is no longer uniform, as it starts)."""
    out, previous = [], None
    for row in run.rows:
        x = row.get("spsa_weights")
        if x and (x != previous if previous is not None else len(set(x)) > 1):
            out.append(row)
        previous = x
    return out


def applied_rows(run: Run) -> list[dict[str, Any]]:
    """The rows of the epochs whose J applied the weights: past the warm-up, whose J is the
    plain mean. Runs recorded before 0.3.0 log their warm-up's x as if applied; those rows
    are left out. Without the run's weighting, every row as logged."""
    if run.weighting is None:
        return run.rows
    return [r for r in run.rows if rules.is_active(run.weighting, r["epoch"])]


def signals_by_entry(rows: list[dict[str, Any]], by_task: bool) -> dict[int, list[float]]:
    """The signal values of each entry, in epoch order: entries are train tasks (`by_task`)
    or meta-batch slots."""
    out: dict[int, list[float]] = {}
    for row in rows:
        signal = row.get("weight_signal")
        entries = row.get("train_tasks") if by_task else range(len(signal or ()))
        if not signal or not entries:
            continue
        for entry, value in zip(entries, signal, strict=True):
            out.setdefault(entry, []).append(value)
    return out


def hindsight_corr(run: Run) -> float | None:
    """Mean over the epochs whose weights vary of r(applied p, the optimum at hindsight's
    estimates): each entry's mean over the run of its signal less its batch's mean, put
    back on the epoch's level (the batch's mean)."""
    if run.weighting is None:
        return None
    centred = [
        {**row, "weight_signal": [v - statistics.fmean(signal) for v in signal]}
        for row in run.rows
        if (signal := row.get("weight_signal"))
    ]
    mean_of = {
        e: statistics.fmean(v) for e, v in signals_by_entry(centred, run.weights_by_task).items()
    }
    corrs = []
    for row in applied_rows(run):
        applied, signal = row.get("relative_weights"), row.get("weight_signal")
        if not applied or not signal or len(set(applied)) < 2:
            continue
        entries = row["train_tasks"] if run.weights_by_task else range(len(signal))
        estimate = statistics.fmean(signal) + torch.tensor(
            [mean_of[e] for e in entries], dtype=torch.float64
        )
        rule = run.weighting.rule
        best = rule.relative(rule.optimum(estimate))
        r = correlation(torch.tensor(applied, dtype=torch.float64), best)
        if r is not None:
            corrs.append(r)
    return mean_or_none(corrs)


def weight_trace(run: Run) -> WeightTrace | None:
    """None for a run without weights (maml)."""
    applied = applied_rows(run)
    weights = [w for row in applied if (w := row.get("relative_weights"))]
    if not weights:
        return None
    corrs = [c for row in applied if (c := row.get("weight_signal_corr")) is not None]
    xs = np.array([x for row in run.rows if (x := row.get("spsa_weights"))], dtype=float)
    moves = float((np.diff(xs, axis=0) != 0).sum(axis=0).mean()) if len(xs) > 1 else None
    fed = signals_by_entry(update_rows(run), run.weights_by_task)
    entries = sorted(e for e in fed if e < xs.shape[-1])
    drawn_again = [v for v in signals_by_entry(run.rows, True).values() if len(v) > 1]
    designed = [c for row in run.rows if (c := row.get("weight_design_corr")) is not None]
    return WeightTrace(
        run.arm,
        run.task,
        run.seed,
        min(min(w) for w in weights),
        max(max(w) for w in weights),
        mean_or_none(corrs),
        len(corrs),
        moves,
        _pearson([xs[-1, e] for e in entries], [statistics.fmean(fed[e]) for e in entries]),
        _pearson([v[0] for v in drawn_again], [statistics.fmean(v[1:]) for v in drawn_again]),
        mean_or_none(designed),
        hindsight_corr(run),
    )
