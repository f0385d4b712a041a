"""The paper's Table I and a reviewer's evaluation, from stored metrics.

Table I, per arm (an algorithm with its weighting options) and phase (train = post-adaptation
meta-train, test = meta-test): the maximum success rate over a run's epochs, mean and spread
over seeds per task, then the mean over tasks; the relative change against `maml`; and the
env steps and wall time at which a run first reaches a success threshold.

The maximum over noisy evaluations grows with their number, so it is biased upwards. The
evaluation section adds, per run, the mean of the last 3 meta-tests and the final meta-test
(on the spec's `final_test_tasks` held-out tasks, all 50 of ML1's by default), and for each
of the three statistics, across seeds, each arm's paired difference to the baseline (seeds
paired: the same seed gives both arms the same initial policy and task draws): its mean, the
two-sided paired t test's 95 % interval and p, the exact sign-flip p (every assignment of
signs to the per-seed differences), the percentile bootstrap interval beside them (at small
n it is too narrow), and the smallest effect this many seeds find with 80 % power at the
differences' sd. Every sd is the sample sd (n - 1).

The weights section shows, per run of a weighting arm, how far the relative weights moved
and whether they followed the per-task signal that fed them.

The adaptation section gives, per run, the adaptation gain (post- minus pre-adaptation
meta-train success and return over the second half of training, with a block bootstrap
interval; core/analysis/adaptation.py), per train class on task sets, and the policy's exploration
noise at the end of training; and across seeds, the mean and sd of each run's gain.

Unfinished runs are reported apart, never averaged in.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from core.analysis.adaptation import AdaptationGain, adaptation_gain
from core.analysis.paired import Paired, compare_paired, mean_or_none, sd_or_none, spread
from core.envs.tasks import TASK_SETS, set_classes
from core.weighting import rules
from core.weighting.rules import WeightingConfig, correlation

PHASES = {"train": "train_success_post", "test": "test_success"}


@dataclass(frozen=True)
class Run:
    experiment_id: int
    task: str
    arm: str  # the algorithm, with its weighting options (`ExperimentSpec.arm`) or a label
    seed: int
    finished: bool
    rows: list[dict[str, Any]]  # metric rows ordered by epoch
    weighting: WeightingConfig | None = None  # the run's weighting; None for maml
    # The trained policy's mean sigma where its rows do not record it (runs recorded before
    # the policy_std column: read from the policy saved with them); else None.
    saved_policy_std: float | None = None

    @property
    def weights_by_task(self) -> bool:
        """x has one entry per train task, not per meta-batch slot."""
        return self.weighting is not None and self.weighting.by == "task"


def ema(values: list[float], coefficient: float = 0.8) -> list[float]:
    """ema_t = c * ema_{t-1} + (1 - c) * x_t, started at the first value (the paper's figures)."""
    out: list[float] = []
    for x in values:
        out.append(x if not out else coefficient * out[-1] + (1 - coefficient) * x)
    return out


def max_success(run: Run, phase: str) -> float | None:
    values = [r[PHASES[phase]] for r in run.rows if r[PHASES[phase]] is not None]
    return max(values) if values else None


def last_mean(run: Run, k: int = 3) -> float | None:
    """Mean meta-test success of the run's last k evaluations."""
    values = [r["test_success"] for r in run.rows if r["test_success"] is not None][-k:]
    return statistics.fmean(values) if values else None


def final_score(run: Run) -> float | None:
    """The final meta-test on `final_test_tasks` held-out tasks (the last epoch's row)."""
    return run.rows[-1].get("final_test_success") if run.rows else None


EVALUATION_STATISTICS: dict[str, tuple[str, Callable[[Run], float | None]]] = {
    "max": ("max over meta-tests (the paper's)", lambda run: max_success(run, "test")),
    "last3": ("mean of the last 3 meta-tests", last_mean),
    "final": ("final meta-test (final_test_tasks held-out tasks)", final_score),
}


def final_std(run: Run) -> float | None:
    """The policy's mean exploration sigma at the end of training."""
    last = run.rows[-1].get("policy_std") if run.rows else None
    return last if last is not None else run.saved_policy_std


@dataclass(frozen=True)
class RunAdaptation:
    """What one run's inner step added, and how much noise its policy ended with."""

    arm: str
    task: str
    seed: int
    gain: AdaptationGain | None
    final_std: float | None


def first_reach(run: Run, phase: str, threshold: float) -> tuple[int | None, float | None]:
    """(env steps, wall seconds) at the first epoch whose success is >= threshold."""
    seconds = 0.0
    for r in run.rows:
        seconds += r["epoch_seconds"]
        value = r[PHASES[phase]]
        if value is not None and value >= threshold:
            return r["env_steps"], seconds
    return None, None


@dataclass
class Cell:
    mean: float | None
    std: float | None
    n_seeds: int
    steps_to_threshold: float | None  # mean over the seeds that reached it
    seconds_to_threshold: float | None
    reached: int  # seeds that reached the threshold


@dataclass
class Evaluation:
    """One statistic of one arm on one task: over seeds, and paired against the baseline."""

    mean: float | None
    std: float | None
    n_seeds: int
    versus_baseline: Paired | None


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


@dataclass
class Report:
    threshold: float
    tasks: list[str]
    arms: list[str]
    baseline: str
    # table[phase][arm][task or "mean"]
    table: dict[str, dict[str, dict[str, Cell]]] = field(default_factory=dict)
    relative_to_maml: dict[str, dict[str, float | None]] = field(default_factory=dict)
    # evaluation[task][statistic][arm]
    evaluation: dict[str, dict[str, dict[str, Evaluation]]] = field(default_factory=dict)
    weights: list[WeightTrace] = field(default_factory=list)  # finished runs with weights
    unfinished: list[int] = field(default_factory=list)
    # by_class[task set][arm]: per held-out class, (mean, sample sd, n) over seeds of the
    # final meta-test's success (the last meta-test's where a run has no final one)
    by_class: dict[str, dict[str, list[tuple[float | None, float | None, int]]]] = field(
        default_factory=dict
    )
    adaptation: list[RunAdaptation] = field(default_factory=list)  # finished runs
    # adaptation_over_seeds[task][arm]: (mean, sample sd, n) over seeds of each run's mean
    # success gain, and of its final sigma
    adaptation_over_seeds: dict[
        str, dict[str, dict[str, tuple[float | None, float | None, int]]]
    ] = field(default_factory=dict)


def held_out_by_class(run: Run) -> list[float | None] | None:
    """A task-set run's success per held-out class at its end."""
    for name in ("final_test_success_by_class", "test_success_by_class"):
        found = [r[name] for r in run.rows if r.get(name) is not None]
        if found:
            return list(found[-1])
    return None


def class_cells(
    finished: list[Run], task: str, arm: str
) -> list[tuple[float | None, float | None, int]]:
    runs = [r for r in finished if r.task == task and r.arm == arm]
    per_run = [v for r in runs if (v := held_out_by_class(r)) is not None]
    # As tuples, not Spread: the report's JSON gives each cell as [mean, sd, n].
    cells = [(s.mean, s.sd, s.n) for s in map(spread, zip(*per_run, strict=True))]
    return cells or [(None, None, 0)] * len(set_classes(task, "test"))


def over_seeds(
    adaptation: list[RunAdaptation], task: str, arm: str
) -> dict[str, tuple[float | None, float | None, int]]:
    """Each run's mean success gain, and its final sigma, as (mean, sample sd, n) over seeds."""
    runs = [a for a in adaptation if a.task == task and a.arm == arm]
    gain = spread(a.gain.success.mean if a.gain else None for a in runs)
    sigma = spread(a.final_std for a in runs)
    return {
        "success_gain": (gain.mean, gain.sd, gain.n),
        "final_std": (sigma.mean, sigma.sd, sigma.n),
    }


def evaluate(
    finished: list[Run], task: str, arms: list[str], baseline: str
) -> dict[str, dict[str, Evaluation]]:
    out: dict[str, dict[str, Evaluation]] = {}
    for name, (_, statistic) in EVALUATION_STATISTICS.items():
        per_arm: dict[str, dict[int, float]] = {
            arm: {
                r.seed: v
                for r in finished
                if r.task == task and r.arm == arm and (v := statistic(r)) is not None
            }
            for arm in arms
        }
        base = per_arm.get(baseline, {})
        out[name] = {}
        for arm, by_seed in per_arm.items():
            values = list(by_seed.values())
            paired = [v - base[s] for s, v in sorted(by_seed.items()) if s in base]
            out[name][arm] = Evaluation(
                mean_or_none(values),
                sd_or_none(values),
                len(values),
                None if arm == baseline else compare_paired(paired),
            )
    return out


def build_report(runs: list[Run], threshold: float = 0.5, baseline: str = "maml") -> Report:
    finished = [r for r in runs if r.finished]
    tasks = sorted({r.task for r in runs})
    arms = sorted({r.arm for r in runs}, key=lambda a: (a != baseline, a))
    report = Report(
        threshold,
        tasks,
        arms,
        baseline,
        unfinished=sorted(r.experiment_id for r in runs if not r.finished),
    )
    report.evaluation = {task: evaluate(finished, task, arms, baseline) for task in tasks}
    traces = [t for r in finished if (t := weight_trace(r)) is not None]
    report.weights = sorted(traces, key=lambda t: (t.task, arms.index(t.arm), t.seed))
    report.adaptation = [
        RunAdaptation(r.arm, r.task, r.seed, adaptation_gain(r.rows), final_std(r))
        for r in sorted(finished, key=lambda r: (r.task, arms.index(r.arm), r.seed))
    ]
    report.adaptation_over_seeds = {
        task: {arm: over_seeds(report.adaptation, task, arm) for arm in arms} for task in tasks
    }
    report.by_class = {
        task: {arm: class_cells(finished, task, arm) for arm in arms}
        for task in tasks
        if task in TASK_SETS
    }
    for phase in PHASES:
        report.table[phase] = {}
        for arm in arms:
            cells: dict[str, Cell] = {}
            for task in tasks:
                group = [r for r in finished if r.task == task and r.arm == arm]
                maxima = [m for r in group if (m := max_success(r, phase)) is not None]
                reached = [
                    (float(steps), seconds)
                    for r in group
                    for steps, seconds in [first_reach(r, phase, threshold)]
                    if steps is not None and seconds is not None
                ]
                cells[task] = Cell(
                    mean_or_none(maxima),
                    sd_or_none(maxima),
                    len(maxima),
                    mean_or_none([s for s, _ in reached]),
                    mean_or_none([t for _, t in reached]),
                    len(reached),
                )
            per_task = [c.mean for c in cells.values() if c.mean is not None]
            complete = len(per_task) == len(tasks)
            cells["mean"] = Cell(
                mean_or_none(per_task) if complete else None,
                sd_or_none(per_task) if complete else None,
                min((c.n_seeds for c in cells.values()), default=0),
                None,
                None,
                0,
            )
            report.table[phase][arm] = cells
        base = report.table[phase].get(baseline, {}).get("mean")
        report.relative_to_maml[phase] = {
            a: (
                None
                if base is None or base.mean in (None, 0) or cells["mean"].mean is None
                else cells["mean"].mean / base.mean - 1
            )
            for a, cells in report.table[phase].items()
        }
    return report
