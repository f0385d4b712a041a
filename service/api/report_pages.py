"""The report as text: Table I, the paired evaluation, the held-out classes and the weights
as cells, Markdown and one HTML page. The statistics are core/analysis/report.py's; this only
writes them out (the API's report pages, and each study's report.md and report.html)."""

from __future__ import annotations

import html
import math

from core.analysis.paired import Interval, Paired, Spread
from core.analysis.report import EVALUATION_STATISTICS, Report
from core.analysis.runs import PHASES
from core.analysis.sequential import Design, Look, StoppingRule, in_words, interval_text
from core.envs.tasks import set_classes


def fmt(value: float | None, pattern: str = "{:.3f}") -> str:
    return "-" if value is None else pattern.format(value)


def spread_cell(value: Spread) -> str:
    """mean ± sample sd (n=N), '-' where missing."""
    return f"{fmt(value.mean)} ± {fmt(value.sd)} (n={value.n})"


def table_rows(report: Report, phase: str) -> list[list[str]]:
    """One phase of Table I as text cells, the header first."""
    header = ["arm", *report.tasks, "mean", f"vs {report.baseline}", "steps to threshold"]
    rows = [header]
    for arm, cells in report.table[phase].items():
        row = [arm]
        row += [
            f"{fmt(cells[t].mean)} ± {fmt(cells[t].std)} (n={cells[t].n_seeds})"
            for t in report.tasks
        ]
        row += [
            fmt(cells["mean"].mean),
            fmt(report.relative_to_maml[phase][arm], "{:+.1%}"),
            ", ".join(f"{t}: {fmt(cells[t].steps_to_threshold, '{:.2e}')}" for t in report.tasks),
        ]
        rows.append(row)
    return rows


def class_rows(report: Report, task: str) -> list[list[str]]:
    """A task set's held-out classes as text cells, the header first."""
    rows = [["arm", *set_classes(task, "test")]]
    for arm, cells in report.by_class[task].items():
        rows.append([arm, *(f"{fmt(m)} ± {fmt(sd)} (n={n})" for m, sd, n in cells)])
    return rows


CLASS_CAPTION = (
    "Success on each held-out class at the end of a run (the final meta-test), mean ± sample "
    "sd over seeds"
)


def _interval(paired: Paired | None) -> str:
    if paired is None:
        return "-"
    if paired.n < 2:  # one pair: a difference, not an interval
        return f"{paired.mean:+.3f} (n=1, no interval)"
    b = paired.bootstrap
    return (
        f"{paired.mean:+.3f} [{fmt(paired.t_low, '{:+.3f}')}, {fmt(paired.t_high, '{:+.3f}')}]"
        f" (n={paired.n}) p={fmt(paired.t_p, '{:.3f}')}, sign-flip p={paired.sign_flip_p:.3f};"
        f" bootstrap [{b.low:+.3f}, {b.high:+.3f}]; detectable {fmt(paired.detectable)}"
    )


def evaluation_rows(report: Report, task: str) -> list[list[str]]:
    """Meta-test statistics of one task as text cells, the header first."""
    header = ["arm"]
    for label, _ in EVALUATION_STATISTICS.values():
        header += [label, f"minus {report.baseline}: mean [95 % t CI], tests"]
    rows = [header]
    for arm in report.arms:
        row = [arm]
        for name in EVALUATION_STATISTICS:
            e = report.evaluation[task][name][arm]
            row += [f"{fmt(e.mean)} ± {fmt(e.std)} (n={e.n_seeds})", _interval(e.versus_baseline)]
        rows.append(row)
    return rows


def weight_rows(report: Report) -> list[list[str]]:
    """The weights section as text cells, the header first."""
    header = [
        "arm",
        "task",
        "seed",
        "relative weights, min-max",
        "mean r(p, signal)",
        "epochs",
        "moves per entry",
        "r(final x, signal)",
        "signal repeatability",
        "r(p, optimum at estimates)",
        "r(p, optimum in hindsight)",
    ]
    return [header] + [
        [
            t.arm,
            t.task,
            str(t.seed),
            f"{t.low:.3f}-{t.high:.3f}",
            fmt(t.mean_corr, "{:+.2f}"),
            str(t.epochs_with_corr),
            fmt(t.moves, "{:.1f}"),
            fmt(t.learned_corr, "{:+.2f}"),
            fmt(t.signal_repeatability, "{:+.2f}"),
            fmt(t.design_corr, "{:+.2f}"),
            fmt(t.hindsight_corr, "{:+.2f}"),
        ]
        for t in report.weights
    ]


WEIGHTS_CAPTION = (
    "Relative weights p_i (mean 1) as applied in the objective, over a run's epochs; "
    "Pearson's r between p and the per-task signal that fed the update, averaged over the "
    "epochs where the weights vary (r > 0: tasks with a larger signal weigh more); how many "
    "epochs moved each entry of the weighting's x, on average; r over the entries between x "
    "after the last epoch and the mean signal each was fed (designed sign: positive for "
    "every weighting; the permuted control learns x like tilted and applies it shuffled); "
    "r over the train tasks drawn twice or more between a task's first signal and the mean "
    "of its later ones; the mean over epochs of r between p and the weights of the optimum "
    "at the estimates before the epoch (1: only the design applied; docs/ALGORITHM.md), and "
    "at each entry's mean signal over the whole run (hindsight: the weights that were right)"
)


def _gain(interval: Interval | None, pattern: str = "{:+.3f}") -> str:
    if interval is None:
        return "-"
    return (
        f"{pattern.format(interval.mean)} "
        f"[{pattern.format(interval.low)}, {pattern.format(interval.high)}]"
    )


def _over_seeds(cell: tuple[float | None, float | None, int], pattern: str = "{:+.3f}") -> str:
    mean, sd, n = cell
    return f"{fmt(mean, pattern)} ± {fmt(sd)} (n={n})"


def adaptation_rows(report: Report) -> list[list[str]]:
    """The adaptation gain and the final sigma of each run, then of each arm over seeds."""
    header = ["task", "arm", "seed", "epochs", "success gain [95 % CI]", "return gain [95 % CI]"]
    rows = [[*header, "final sigma"]]
    for a in report.adaptation:
        g = a.gain
        window = "-" if g is None else f"{g.first_epoch}-{g.last_epoch}"
        rows.append(
            [
                a.task,
                a.arm,
                str(a.seed),
                window,
                _gain(g.success if g else None),
                _gain(g.mean_return if g else None, "{:+.1f}"),
                fmt(a.final_std),
            ]
        )
    for task, arms in report.adaptation_over_seeds.items():
        for arm, cells in arms.items():
            if cells["success_gain"][2]:
                gain, sigma = cells["success_gain"], cells["final_std"]
                rows.append(
                    [task, arm, "all", "-", _over_seeds(gain), "-", _over_seeds(sigma, "{:.3f}")]
                )
    return rows


def adaptation_class_rows(report: Report, task: str) -> list[list[str]] | None:
    """A task set's success gain per train class and run; None where no run records it."""
    runs = [a for a in report.adaptation if a.task == task and a.gain and a.gain.success_by_class]
    if not runs:
        return None
    rows = [["arm", "seed", *set_classes(task, "train")]]
    for a in runs:
        assert a.gain is not None and a.gain.success_by_class is not None
        rows.append([a.arm, str(a.seed), *map(_gain, a.gain.success_by_class)])
    return rows


ADAPTATION_CAPTION = (
    "The adaptation gain: post- minus pre-adaptation meta-train success (and return) on the "
    "epoch's own tasks, its mean over the second half of training with a circular block "
    "bootstrap 95 % interval (blocks of ceil(sqrt(n)) epochs: consecutive epochs are "
    "correlated); near 0, the inner step adds nothing and the post-adaptation success is a "
    "multi-task policy's. Final sigma: the policy's mean exploration noise at the end of "
    "training (1 at the start). The rows 'all': mean ± sample sd over seeds of the runs' "
    "mean gain and final sigma"
)
ADAPTATION_CLASS_CAPTION = (
    "The success gain per train class, over the second-half epochs whose meta-batch held "
    "the class, with its block bootstrap 95 % interval"
)


def report_caption(report: Report) -> str:
    return f"Maximum success rate, mean ± sample sd over seeds (threshold {report.threshold})"


EVALUATION_CAPTION = (
    "Meta-test success per run, mean ± sample sd over seeds; the mean paired difference to "
    "the baseline with the paired t test's 95 % interval and two-sided p, the exact "
    "sign-flip p, the percentile bootstrap interval (10,000 resamples of the seeds; too "
    "narrow at small n) and the smallest difference these seeds find with 80 % power at "
    "the differences' sample sd (paired t, alpha 0.05)"
)


def sections(report: Report) -> list[tuple[str, str, list[list[str]]]]:
    """(heading, caption, rows) of every table of the report, in order."""
    out = [
        (f"Table I, {phase}", report_caption(report), table_rows(report, phase)) for phase in PHASES
    ]
    out += [
        (f"Evaluation, {task}", EVALUATION_CAPTION, evaluation_rows(report, task))
        for task in report.tasks
    ]
    out += [
        (f"Held-out classes, {task}", CLASS_CAPTION, class_rows(report, task))
        for task in report.by_class
    ]
    if any(a.gain or a.final_std is not None for a in report.adaptation):
        out.append(("Adaptation gain", ADAPTATION_CAPTION, adaptation_rows(report)))
    for task in report.by_class:
        rows = adaptation_class_rows(report, task)
        if rows is not None:
            out.append((f"Adaptation gain by train class, {task}", ADAPTATION_CLASS_CAPTION, rows))
    if report.weights:
        out.append(("Weights", WEIGHTS_CAPTION, weight_rows(report)))
    return out


Section = tuple[str, str, list[list[str]]]  # heading, caption, rows (the header first)


def look_rows(looks: list[Look]) -> list[list[str]]:
    """A sequential design's looks as text cells, the header first."""
    rows = [["pairs", "mean A - B", "sd", "bound c_k", "repeated interval", "decision"]]
    for k in looks:
        bound = fmt(k.bound, "{:.2f}") if math.isfinite(k.bound) else "-"
        interval = interval_text(k) or "unbounded (this look cannot stop)"
        rows.append([str(k.pairs), f"{k.mean:+.3f}", fmt(k.sd), bound, interval, k.verdict])
    return rows


def sequential_section(rule: StoppingRule, design: Design, looks: list[Look]) -> Section:
    """A sweep's stopping rule, its looks so far and its answer in words."""
    a, b = rule.pair
    caption = (
        f"{in_words(rule.pair, design, looks)}. "
        f"Rule: {a} - {b} of {rule.statistic}, paired by seed; alpha {design.alpha:g}, "
        f"margin ±{design.margin:g}, {rule.spending} spending, looks after "
        f"{', '.join(map(str, design.looks))} pairs (docs/ALGORITHM.md, Sequential sweeps)"
    )
    return ("Stopping rule", caption, look_rows(looks))


def _unfinished_note(report: Report) -> str:
    return f"Not finished (left out): runs {report.unfinished}" if report.unfinished else ""


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table's lines."""
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def to_markdown(report: Report, first: Section | None = None) -> str:
    """The report's sections, after `first` where given (a sequential sweep's)."""
    lines: list[str] = []
    for heading, caption, (header, *rows) in [*([first] if first else []), *sections(report)]:
        lines += [f"### {heading}", "", caption, ""]
        lines += markdown_table(header, rows)
        lines.append("")
    if report.unfinished:
        lines.append(_unfinished_note(report))
    return "\n".join(lines)


def to_html(
    report: Report,
    title: str,
    curves: str | None = None,
    links: list[tuple[str, str]] | None = None,
    first: tuple[Section, str] | None = None,
) -> str:
    """The report as one HTML page; `curves`: the address of its learning-curve figure;
    `links`: (text, address) pairs shown above it, where the report is one of a service's
    pages (the dashboard, its runs); `first`: a section before the rest, with the address of
    its figure (a sequential sweep's looks)."""
    e = html.escape
    parts = [
        f"<!doctype html><meta charset='utf-8'><title>{e(title)} report</title>",
        "<style>body{font:14px system-ui}td,th{padding:3px 8px;text-align:left;"
        "border-bottom:1px solid #ddd}table{border-collapse:collapse}</style>",
    ]
    if links:
        anchors = " · ".join(f"<a href='{e(href)}'>{e(text)}</a>" for text, href in links)
        parts.append(f"<nav class='links'>{anchors}</nav>")
    parts.append(f"<h1>{e(title)}</h1>")
    figures = {} if first is None else {first[0][0]: first[1]}
    for heading, caption, (header, *rows) in [*([first[0]] if first else []), *sections(report)]:
        parts.append(f"<h2>{e(heading)}</h2><p>{e(caption)}</p>")
        if heading in figures:
            parts.append(f"<img src='{e(figures[heading])}' alt='{e(heading)}'>")
        parts.append("<table><tr>")
        parts += [f"<th>{e(h)}</th>" for h in header]
        parts.append("</tr>")
        parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in rows]
        parts.append("</table>")
    if report.unfinished:
        parts.append(f"<p>{e(_unfinished_note(report))}</p>")
    if curves is not None:
        parts.append(f"<h2>Curves</h2><img src='{e(curves)}' alt='learning curves'>")
    return "".join(parts)
