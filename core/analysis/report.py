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

from collections.abc import Callable
from dataclasses import dataclass, field

from core.analysis.adaptation import AdaptationGain, adaptation_gain
from core.analysis.paired import Paired, compare_paired, mean_or_none, sd_or_none, spread
from core.analysis.runs import (
    PHASES,
    Run,
    final_score,
    final_std,
    first_reach,
    held_out_by_class,
    last_mean,
    max_success,
)
from core.analysis.weights import WeightTrace, weight_trace
from core.envs.tasks import TASK_SETS, set_classes

EVALUATION_STATISTICS: dict[str, tuple[str, Callable[[Run], float | None]]] = {
    "max": ("max over meta-tests (the paper's)", lambda run: max_success(run, "test")),
    "last3": ("mean of the last 3 meta-tests", last_mean),
    "final": ("final meta-test (final_test_tasks held-out tasks)", final_score),
}


@dataclass(frozen=True)
class RunAdaptation:
    """What one run's inner step added, and how much noise its policy ended with."""

    arm: str
    task: str
    seed: int
    gain: AdaptationGain | None
    final_std: float | None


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
