"""The paper-budget suite's summary: results/paper-budget/SUMMARY.md and curves.svg.

It reads the three studies' recorded runs (results/paper-budget/*/runs/) and writes the
statistics results/paper-budget/PLAN.md fixed before the first run: Table I in the paper's
form beside the final held-out score, each level against the paper's, SPSA-Delta against
maml on their paired seed, the time to a threshold, and ML10 beside the published MAML
numbers. It writes nothing until every run of the plan is recorded (no interim look).

    python benchmarks/paper_budget.py [--results results]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from study import STUDIES, SUITES, load_runs, run_name  # noqa: E402

from core.analysis.paired import spread  # noqa: E402
from core.analysis.paper_claims import (  # noqa: E402
    ML10_PUBLISHED,
    PAPER_GAINS,
    PAPER_TABLE_ONE,
    PAPER_TEST_LEVELS,
    TOLERANCE,
    Reach,
    RunSummary,
    below_on_every_seed,
    shared_threshold,
    summarise,
    time_to_reach,
    verdict,
)
from core.analysis.report import build_report  # noqa: E402
from core.analysis.runs import Run  # noqa: E402
from core.analysis.weights import weight_trace  # noqa: E402
from core.envs.tasks import set_classes  # noqa: E402
from service.api.report_pages import (  # noqa: E402
    ADAPTATION_CAPTION,
    adaptation_rows,
    fmt,
    markdown_table,
    spread_cell,
)

SUITE = "paper-budget"
PICK_PLACE, PUSH, ML10 = (
    f"{SUITE}/{s}" for s in ("pick-place-v3-600", "push-v3-1200", "ml10-1.5e7")
)
# The paired comparison: the paper's SPSA-Delta against maml on maml's first seed.
BASELINE, TREATED, PAIRED_SEED = "maml", "paper-delta", 0
ALGORITHM_OF = {BASELINE: "maml", TREATED: "maml-spsa-delta"}  # the paper's name of each arm
THRESHOLD = 0.5
POINTS_NOTE = (
    "the paper's gains (+8 % and +3 % on pick-place, +17 % and +21 % on push) are read as "
    "points of success rate throughout, as its Table I gives them (84 - 76 is its 8 %, 80 - "
    "76 its 4 %), and its pick-place maml level 0.57 is SPSA-Delta's 0.60 less 3 points"
)


def missing_runs(runs: dict[str, list[Run]]) -> list[str]:
    """The plan's runs not yet recorded as finished, as study/arm-sSEED."""
    done = {(name, r.arm, r.seed) for name, found in runs.items() for r in found if r.finished}
    return [f"{n}/{run_name(a, s)}" for n, a, s in SUITES[SUITE] if (n, a, s) not in done]


def of_arm(summaries: list[RunSummary], arm: str) -> list[RunSummary]:
    return [s for s in summaries if s.arm == arm]


def table_one(summaries: dict[str, list[RunSummary]]) -> list[str]:
    header = ["task", "arm", "max train", "max test", "meta-tests a run", "final test (all)"]
    rows = []
    for name in (PICK_PLACE, PUSH):
        for arm in STUDIES[name].arms:
            mine = of_arm(summaries[name], arm)
            rows.append(
                [
                    STUDIES[name].common["task"],
                    arm,
                    spread_cell(spread([s.max_train for s in mine])),
                    spread_cell(spread([s.max_test for s in mine])),
                    ", ".join(str(s.meta_tests) for s in mine),
                    spread_cell(spread([s.final_test for s in mine])),
                ]
            )
    paper = [
        f"{alg} {fmt(PAPER_TABLE_ONE[(alg, 'train')].value, '{:.2f}')} / "
        f"{fmt(PAPER_TABLE_ONE[(alg, 'test')].value, '{:.2f}')}"
        for alg in ("maml", "maml-spsa-delta", "maml-spsa-track")
    ]
    return [
        "## Table I in the paper's form",
        "",
        "The maximum over training of the post-adaptation meta-train success (every epoch) and "
        "of the periodic meta-test success (10 held-out goals every 20 epochs), mean ± sample "
        "sd over runs, beside the final meta-test on all 50 held-out goals after the last "
        "epoch. The maximum is biased upwards: the maximum of noisy meta-tests rises with "
        "their number (the column beside it). The final score is not: it is one evaluation, "
        "on every held-out goal, of the policy training ended with.",
        "",
        *markdown_table(header, rows),
        "",
        "The paper's Table I (maximum, mean of reach, push and pick-place over 5 runs, "
        "train / test): " + "; ".join(paper) + ". This study runs no reach (the reach "
        "studies did, at 2e6 steps), so no three-task mean is formed here.",
        "",
    ]


def against_paper(summaries: dict[str, list[RunSummary]]) -> list[str]:
    rows = []
    for arm, algorithm in ALGORITHM_OF.items():
        level = PAPER_TEST_LEVELS[("pick-place-v3", algorithm)]
        measured = spread([s.max_test for s in of_arm(summaries[PICK_PLACE], arm)])
        rows.append(
            [
                arm,
                spread_cell(measured),
                f"{level.value:.2f}",
                level.source,
                verdict(measured.mean, level),
            ]
        )
    push = spread([s.max_test for s in summaries[PUSH]])
    return [
        "## Against the paper's levels (pick-place-v3, meta-test)",
        "",
        f"A maximum within {TOLERANCE:.2f} of the paper's level matches it (about two binomial "
        "sds of a 10-goal x 10-episode meta-test at 0.57); otherwise it misses, by the gap in "
        "brackets.",
        "",
        *markdown_table(["arm", "max test here", "paper", "from", "verdict"], rows),
        "",
        f"push-v3: maml's maximum meta-test success is {spread_cell(push)}. The paper gives no "
        "per-task level for push, only SPSA-Delta's gains over MAML (+{:.2f} train, +{:.2f} "
        "test, in points), and no SPSA-Delta runs on push here, so push is reported as it "
        "is.".format(*PAPER_GAINS["push-v3"]),
        "",
    ]


def paired(runs: dict[str, list[Run]], summaries: dict[str, list[RunSummary]]) -> list[str]:
    pair = {r.arm: r for r in runs[PICK_PLACE] if r.seed == PAIRED_SEED}
    summarised = {s.arm: s for s in summaries[PICK_PLACE] if s.seed == PAIRED_SEED}
    base, treated = summarised[BASELINE], summarised[TREATED]
    gains = dict(zip(("train", "test"), PAPER_GAINS["pick-place-v3"], strict=True))
    rows = []
    for label, phase, a, b in (
        ("max train", "train", base.max_train, treated.max_train),
        ("max test", "test", base.max_test, treated.max_test),
        ("final test (all)", None, base.final_test, treated.final_test),
    ):
        difference = None if a is None or b is None else b - a
        paper = "-" if phase is None else f"+{gains[phase]:.2f}"
        rows.append([label, fmt(a), fmt(b), fmt(difference, "{:+.3f}"), paper])
    trace = weight_trace(pair[TREATED])
    moved = (
        "no weights were applied"
        if trace is None
        else f"the relative weights applied ranged over [{trace.low:.4f}, {trace.high:.4f}] "
        f"(mean 1), and an entry of x moved in {fmt(trace.moves, '{:.1f}')} epochs on average"
    )
    return [
        f"## SPSA-Delta against maml (pick-place-v3, seed {PAIRED_SEED})",
        "",
        f"One pair ({TREATED} minus {BASELINE}, the same seed: the same initial policy and "
        "task draws). It is a reproduction, not a verdict: no interval or p-value is formed "
        "from one pair, and none is claimed. The paper's gains are in points (above), so each "
        "is set beside the difference.",
        "",
        *markdown_table(["statistic", BASELINE, TREATED, "difference", "paper"], rows),
        "",
        f"How far the weights moved: {moved}.",
        "",
        *time_lines(pair[BASELINE], pair[TREATED]),
    ]


def time_lines(base: Run, treated: Run) -> list[str]:
    shared = shared_threshold(base, treated)
    reaches = [time_to_reach(base, treated, THRESHOLD)]
    if shared is not None:
        reaches.append(time_to_reach(base, treated, shared))

    def when(point: tuple[int | None, float | None]) -> str:
        steps, seconds = point
        return "never" if steps is None else f"{steps:.3g} steps, {fmt(seconds, '{:.0f}')} s"

    def row(reach: Reach) -> list[str]:
        return [
            fmt(reach.threshold),
            when(reach.baseline),
            when(reach.treated),
            fmt(reach.steps_ratio, "{:.2f}"),
            fmt(reach.seconds_ratio, "{:.2f}"),
        ]

    return [
        '### The paper\'s "2 times less time"',
        "",
        f"Env steps and wall seconds until a run's periodic meta-test first reaches "
        f"{THRESHOLD} (primary), and 90 % of the lower of the pair's two maxima (secondary); "
        "the ratios are SPSA-Delta over maml (below 1: SPSA-Delta sooner; the paper's claim is "
        "about 0.5). Wall seconds sum each epoch's own time: the runs shared a 2-core host "
        "with other work and were stopped and resumed between sessions, so the steps are the "
        "comparable measure.",
        "",
        *markdown_table(
            ["threshold", BASELINE, TREATED, "steps ratio", "seconds ratio"],
            [row(r) for r in reaches],
        ),
        "",
    ]


def ml10(summaries: dict[str, list[RunSummary]]) -> list[str]:
    by_seed = sorted(summaries[ML10], key=lambda s: s.seed)
    statistics = {
        "max train": [s.max_train for s in by_seed],
        "max test": [s.max_test for s in by_seed],
        "last-epoch train": [s.last_train for s in by_seed],
        "final test (40 goals)": [s.final_test for s in by_seed],
    }
    header = ["statistic", *(f"seed {s.seed}" for s in by_seed), "mean ± sd"]
    rows = [
        [name, *(fmt(v) for v in values), spread_cell(spread(values))]
        for name, values in statistics.items()
    ]
    published = [
        [name, fmt(p.train.value), fmt(p.test.value), p.statistic, p.train.source]
        for name, p in ML10_PUBLISHED.items()
    ]
    # Each published number beside this MAML's statistic of the same kind, seed by seed.
    ours = {
        "max": (statistics["max train"], statistics["max test"]),
        "final": (statistics["last-epoch train"], statistics["final test (40 goals)"]),
    }
    against = [
        [
            name,
            *(
                (below_on_every_seed(ours[p.statistic][i], level) if p.statistic in ours else "-")
                for i, level in enumerate((p.train, p.test))
            ),
        ]
        for name, p in ML10_PUBLISHED.items()
    ]
    classes = set_classes("ML10", "test")
    by_class = [s.final_by_class or [None] * len(classes) for s in by_seed]
    class_row = [spread_cell(spread(column)) for column in zip(*by_class, strict=True)]
    return [
        "## ML10 beside the published MAML",
        "",
        "Meta-train success is post-adaptation on the epoch's 20 sampled train tasks; "
        "meta-test success is on held-out goals of the 5 held-out classes (10 goals every 5 "
        "epochs; at the end 40 goals, 8 a class, with 3 evaluation episodes each: the plan "
        "meant 40 a class, PLAN.md, Deviations).",
        "",
        *markdown_table(header, rows),
        "",
        *markdown_table(["published", "meta-train", "meta-test", "statistic", "from"], published),
        "",
        "Each seed against each published number of the same statistic (a maximum over "
        "training against the max rows, a final one against the last-epoch train and final "
        "test rows), with each seed's gap. No tolerance was fixed for ML10, so none is applied "
        '(PLAN.md, Deviations: the "matches" this section gave before came from the '
        "pick-place tolerance). The last-epoch train row is the post-adaptation success on "
        "that epoch's 20 sampled train tasks, not an evaluation on every train goal.",
        "",
        *markdown_table(["published", "meta-train", "meta-test"], against),
        "",
        "The final meta-test per held-out class, mean ± sample sd over seeds:",
        "",
        *markdown_table(list(classes), [class_row]),
        "",
        "What in the protocol differs from Meta-World+'s, and could move these numbers: "
        "PLAN.md read Meta-World+'s ML10 example before its change of 2025-04-04 (PLAN.md, "
        "Deviations). Against today's example: a 2 x 128 tanh policy (theirs 2 x 512 tanh; "
        "both a state-independent std, no tanh squash); sampled evaluation actions (theirs "
        "the mean action), whose noise may read lower; 1.5e7 steps (theirs 2e7); periodic "
        "meta-tests on 10 held-out goals (theirs all 200). Meta-World's own numbers come from "
        "a release of the benchmark before v3 (its tasks and rewards then), with their MAML's "
        "own settings. results/ml10-peer/ runs this MAML beside theirs on one protocol.",
        "",
    ]


def adaptation(runs: dict[str, list[Run]]) -> list[str]:
    """Every run's adaptation gain and final sigma, as each study's report gives them."""
    rows = [
        row
        for name in (PICK_PLACE, PUSH, ML10)
        for row in adaptation_rows(build_report(runs[name]))
    ]
    header, body = rows[0], [r for r in rows if r != rows[0]]
    return [
        "## What the inner step adds",
        "",
        "Added on 2026-12-25 (PLAN.md, Deviations), after the suite's results were read: a "
        "statistic PLAN.md did not fix. " + ADAPTATION_CAPTION + ".",
        "",
        *markdown_table(header, body),
        "",
    ]


def recorded(results: Path) -> dict[str, list[Run]]:
    """Each study's recorded runs, by the study's name."""
    return {name: load_runs(STUDIES[name], results / name) for name in (PICK_PLACE, PUSH, ML10)}


def write_summary(results: Path, runs: dict[str, list[Run]]) -> Path:
    """SUMMARY.md and curves.svg under results/paper-budget, from every run of the plan."""
    from service.api.plots import render

    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    out = results / SUITE
    levels = {
        "pick-place-v3": [
            (f"paper {algorithm} test {level.value:.2f}", level.value)
            for algorithm in ALGORITHM_OF.values()
            if (level := PAPER_TEST_LEVELS[("pick-place-v3", algorithm)]).value is not None
        ]
    }
    ml1 = runs[PICK_PLACE] + runs[PUSH]
    summaries = {name: [summarise(r) for r in found] for name, found in runs.items()}
    (out / "curves.svg").write_bytes(
        render(ml1, "svg", "paper budget: ML1 at the paper's epochs", levels, shared_steps=True)
    )
    lines = [
        "# The paper-budget suite: summary",
        "",
        f"Written by `python benchmarks/paper_budget.py` at commit {commit} from the runs "
        "recorded under this folder; each study's STUDY.md gives the commit, CPU and resumes "
        "of every run, and PLAN.md fixed every statistic here before the first run. This "
        "script was written on 2026-12-22, after the suite's first run was recorded and "
        "before any of its results was read, and computes those statistics only; it was "
        "mended on 2026-12-25, after they were read, as PLAN.md's Deviations record (the "
        "paper's percentages read as points throughout, ML10 set beside the published "
        "numbers seed by seed without a tolerance, the final ML10 meta-test's size said as it "
        "ran, and the adaptation gain added). Curves "
        "(EMA 0.8, every ML1 panel on one env-steps scale, the paper's pick-place levels "
        "dotted): curves.svg.",
        "",
        f"The paper's percentages: {POINTS_NOTE}.",
        "",
        "Lost work: one claim of pick-place maml seed 0 (epochs 72 to about 135, on "
        "2026-12-22) was lost with its machine before it was recorded; those epochs were "
        "computed again from the epoch-71 checkpoint, and runs/maml-s0.json lists the seven "
        "recorded claims only (PLAN.md, Deviations, item 5).",
        "",
        *table_one(summaries),
        *against_paper(summaries),
        *paired(runs, summaries),
        *ml10(summaries),
        *adaptation(runs),
    ]
    path = out / "SUMMARY.md"
    path.write_text("\n".join(lines))
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--results", type=Path, default=ROOT / "results")
    args = p.parse_args()
    runs = recorded(args.results)
    if missing := missing_runs(runs):
        sys.exit(f"not written: {len(missing)} runs of the plan are not recorded: {missing}")
    print(f"wrote {write_summary(args.results, runs)}")


if __name__ == "__main__":
    main()
